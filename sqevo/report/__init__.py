"""The paper's results from a study directory: ``python -m sqevo.report STUDY_DIR [out=DIR]``.

- ``stats``: mean | std, the two-sided Mann-Whitney U test (scipy), Cliff's delta, markers;
- ``data``: a study directory read back (missing runs listed, not fatal);
- ``figures``: the curves, scatter, top-1% composition, pair-plots and paths (matplotlib);
- ``render``: robots pictured with MuJoCo's own offscreen renderer;
- ``build``: the table, the claims decided from the data, ``report.md`` and ``report.html``.
"""

from sqevo.report.build import build_report

__all__ = ["build_report"]
