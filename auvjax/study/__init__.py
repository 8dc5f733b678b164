"""Studies over many runs: ultimate bounds, scaling laws, Theorem 1, stresses, laws compared, fleets.

Library contract::

    load_study(path) -> Study                 # check an ultimate-bound study file (auvjax.study.config)
    run_study(study, out_dir) -> StudyRun     # run it on the sweep engine, resumable (runner)
    analyse(study, out_dir) -> Analysis       # the numbers, from the store (analysis)
    write_report(study, out_dir)              # report.md, PNGs, summary.json (any kind)
    register_study_kind(StudyKind(...))       # a new kind: auvjax study NAME (auvjax.study.kind)

and the pieces: :mod:`auvjax.study.kind` (the framework: a kind is a declaration),
:mod:`auvjax.study.stats` (bootstrap CIs, log-log fits, paired comparisons),
:mod:`auvjax.study.bound` (Theorem 1 with optimised free constants),
:mod:`auvjax.study.suprema` (the q̄_i1 / W̄ pass).
"""

from __future__ import annotations

from .config import Study as Study
from .config import StudyError as StudyError
from .config import load_study as load_study
from .config import study_from_dict as study_from_dict
from .kind import CheckedStudy as CheckedStudy
from .kind import StudyFile as StudyFile
from .kind import StudyKind as StudyKind
from .kind import StudyPass as StudyPass
from .runner import StudyRun as StudyRun
from .runner import register_study_kind as register_study_kind
from .runner import run_study as run_study
from .runner import write_report as write_report


def analyse(*args, **kwargs):
    """See :func:`auvjax.study.analysis.analyse`."""
    from .analysis import analyse as _analyse

    return _analyse(*args, **kwargs)
