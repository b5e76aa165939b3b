"""What the supervisor records and shows (host): the CSV event log, MCAP recordings, the Foxglove
live view and the scene (table, markers, robot) both draw."""

from pi.logs.eventlog import read_csv
from pi.logs.mcap_log import read_mcap


def read_log(path):
    """A parsed log (pi.logs.eventlog.Log) of a CSV event log or an MCAP recording (.mcap)."""
    return read_mcap(path) if str(path).endswith(".mcap") else read_csv(path)
