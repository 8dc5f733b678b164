"""Test-only components: a law and a vehicle defined outside the package, as a user would."""
