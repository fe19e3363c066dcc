"""Tables: CSV recordings imported (with presets), topics exported as CSV or Parquet, OpenSim's .sto and .trc.

The names below are loaded when first used: exporting a topic to Parquet needs neither the CSV
importer nor pandas (a third of ``armtrack export``'s start-up).
"""

import importlib

_HOMES = {
    "import_csv": "armtrack.formats.tables.csv_import",
    "export_topic": "armtrack.formats.tables.export",
    "topic_table": "armtrack.formats.tables.export",
    "write_sto": "armtrack.formats.tables.opensim",
    "write_trc": "armtrack.formats.tables.opensim",
}

__all__ = list(_HOMES)


def __getattr__(name: str):
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)
