"""The viewer options of record, simulate and replay (kept apart from :mod:`sanav_replay.live_view`
so building the command line imports nothing of it)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sanav_replay.live_view import LiveViewers

DEFAULT_FOXGLOVE_PORT = 8765
DEFAULT_RERUN_PORT = 9876


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--view [URL]`` and ``--foxglove [[HOST:]PORT]``."""
    parser.add_argument("--view", nargs="?", const="", default=None, metavar="URL",
                        help="stream the run live to a Rerun viewer: rerun+http://HOST:PORT/proxy (a running viewer "
                             "or `rerun --serve-grpc`), a port, or no value to spawn a local viewer")
    parser.add_argument("--foxglove", nargs="?", const=str(DEFAULT_FOXGLOVE_PORT), default=None,
                        metavar="[HOST:]PORT",
                        help="serve the live topics to the Foxglove app at ws://HOST:PORT "
                             f"(default 127.0.0.1:{DEFAULT_FOXGLOVE_PORT})")


def open_viewers(view: str | None, foxglove: str | None) -> LiveViewers | None:
    """The viewers asked for; None (nothing imported, no thread) when neither option is given."""
    if view is None and foxglove is None:
        return None
    from sanav_replay.live_view import open_viewers as _open

    return _open(view, foxglove)
