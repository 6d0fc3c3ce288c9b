"""Live-run recording: frame sources, the live loop and the writer that never loses a run."""
