"""Studies over many runs: ultimate bounds, scaling laws, Theorem 1, laws compared.

Library contract::

    load_study(path) -> Study                 # check a study file (auvjax.study.config)
    run_study(study, out_dir) -> StudyRun     # run it on the sweep engine, resumable (runner)
    analyse(study, out_dir) -> Analysis       # the numbers, from the store (analysis)
    write_report(study, out_dir)              # report.md, PNGs, summary.json (report)

and the pieces: :mod:`auvjax.study.stats` (bootstrap CIs, log-log fits, paired
comparisons), :mod:`auvjax.study.bound` (Theorem 1 with optimised free constants),
:mod:`auvjax.study.supremum` (the q̄_i1 / W̄ pass).
"""

from __future__ import annotations

from .config import Study as Study
from .config import StudyError as StudyError
from .config import load_study as load_study
from .config import study_from_dict as study_from_dict
from .runner import StudyRun as StudyRun
from .runner import run_study as run_study


def analyse(*args, **kwargs):
    """See :func:`auvjax.study.analysis.analyse`."""
    from .analysis import analyse as _analyse

    return _analyse(*args, **kwargs)


def write_report(*args, **kwargs):
    """See :func:`auvjax.study.report.write_report` (imported on use: it loads matplotlib)."""
    from .report import write_report as _write_report

    return _write_report(*args, **kwargs)
