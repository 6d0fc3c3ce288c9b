"""sanav-replay: record, replay, view and analyse shape-aware navigation runs."""

__version__ = "0.1.0"
