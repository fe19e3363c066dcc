"""Tables: CSV recordings imported (with presets), topics exported as CSV or Parquet, OpenSim's .sto and .trc.
"""

from armtrack.formats.tables.csv_import import import_csv
from armtrack.formats.tables.export import export_topic, topic_table
from armtrack.formats.tables.opensim import write_sto, write_trc

__all__ = ["import_csv", "export_topic", "topic_table", "write_sto", "write_trc"]
