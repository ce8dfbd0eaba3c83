"""``python -m sqevo.report STUDY_DIR [out=DIR]``: the report of a study directory."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from sqevo.evo.study import StudyError


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    log = logging.getLogger("sqevo.report")
    log.setLevel(logging.INFO)
    argv = sys.argv[1:] if argv is None else argv
    if not argv or any(a in ("-h", "--help", "help") for a in argv):
        sys.stdout.write("usage: python -m sqevo.report STUDY_DIR [out=DIR]\n")
        return 0 if argv else 2
    study_dir, out = Path(argv[0]), None
    for item in argv[1:]:
        if not item.startswith("out="):
            log.error("bad command line: %r (expected out=DIR)", item)
            return 2
        out = Path(item[4:])
    from sqevo.report.build import build_report

    try:
        page = build_report(study_dir, out)
    except StudyError as err:
        log.error("bad command line: %s", err)
        return 2
    log.info("report: %s (and report.md beside it)", page)
    return 0


if __name__ == "__main__":
    sys.exit(main())
