"""Make sample_logs/broad_09_excerpt.mcap from the BROAD trial it excerpts.

Usage (from the repository root, with the BROAD trials at ../shared/data/broad):

    python sample_logs/make_broad_sample.py ../shared/data/broad/09_undisturbed_fast_rotation_with_breaks_B.csv.gz

The excerpt is the trial's first 75 s (fast rotation, a rest break, fast rotation again),
imported with ``armtrack import --preset broad --segment forearm``.
"""

import sys
import tempfile
from pathlib import Path

import pandas as pd

from armtrack.formats.tables.csv_import import BROAD, import_csv

SECONDS = 75.0
OUT = Path(__file__).with_name("broad_09_excerpt.mcap")


def main(trial: str) -> None:
    table = pd.read_csv(trial)
    excerpt = table[table["t"] < SECONDS]
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "broad_09_excerpt.csv"
        excerpt.to_csv(csv, index=False)
        report = import_csv(str(csv), BROAD, "forearm", OUT)
    print(report.to_text())


if __name__ == "__main__":
    main(sys.argv[1])
