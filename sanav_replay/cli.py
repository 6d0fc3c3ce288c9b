"""The ``sanav`` command line: a thin parser over the subcommand modules.

Exit codes: 0 ok, 1 a check failed, 2 usage error, 3 bad or damaged input.
Every :class:`~sanav_replay.errors.SanavError` becomes one line on stderr and its exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from sanav_replay import __version__
from sanav_replay.errors import EXIT_USAGE, SanavError

COMMANDS: dict[str, str] = {
    # name: module under sanav_replay.commands (each adds one line here)
    "info": "info",
    "plan": "plan",
    "recover": "recover",
    "calibrate": "calibrate",
    "train-detector": "train_detector",
    "simulate": "simulate",
    "record": "record",
    "replay": "replay",
    "check": "check",
    "stats": "stats",
    "demo": "demo",
    "import": "import_",
    "label": "label",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        print(f"sanav: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sanav", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--version", action="version", version=f"sanav-replay {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"sanav_replay.commands.{module_name}")
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args))
    except SanavError as err:
        print(f"sanav {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"sanav {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
