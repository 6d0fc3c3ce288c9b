# PYTHON_ARGCOMPLETE_OK
"""The ``sanav`` command line: one parser over the subcommand modules in sanav_replay/commands/.

Exit codes: 0 ok, 1 a check failed or no path, 2 usage error, 3 bad or damaged input, 130
interrupted; a run's end (record, simulate) maps to its code in :mod:`sanav_replay.run_end`.
Every :class:`~sanav_replay.errors.SanavError` becomes one line on stderr and its exit code;
with ``--json`` it is also the JSON error object on stdout (see :mod:`sanav_replay.json_output`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Iterator, Sequence
from typing import Any

from sanav_replay import __version__
from sanav_replay.errors import EXIT_INTERRUPTED, SanavError, UsageError

DESCRIPTION = """\
Record differential-drive robot runs under an overhead camera to MCAP logs, replay them
offline through obstacle detection, shape-aware A* planning and Viola-Jones/KLT/Kalman
tracking, compare with what was recorded, write Rerun (.rrd) files and compute
repeatability statistics over repeated trials."""

EPILOG = """\
examples:
  sanav demo                                     replay the shipped sample logs, write a report
  sanav simulate --scenario case1 --trials 3 --out runs/
  sanav replay runs/ --set detection.threshold=180 --rrd out/
  sanav check sample_logs/                       regression check (exit 1 if anything moved)
  sanav params planner                           parameters with defaults, units and ranges

Every reporting command takes --json (schemas in sanav_replay/schemas/).
exit codes: 0 ok, 1 check failed or no path, 2 usage error, 3 bad or damaged input, 130 interrupted;
  record/simulate: 4 camera lost, 5 wheels error, 6 bus watchdog, 7 track lost, 8 log write failed.
environment: SANAV_KERNELS=auto|jit|aot (planner kernels), SANAV_JPEG=auto|opencv (frame
decoding); `sanav --version` says how both run here.
shell completion: eval "$(register-python-argcomplete sanav)"   (bash, zsh)
                  register-python-argcomplete --shell fish sanav | source   (fish)"""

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
    "wheels": "wheels",
    "params": "params",
    "import": "import_",
    "label": "label",
}


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the epilog's layout and appends "(default: X)" to options whose help does not say it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text or default in (None, False, [], argparse.SUPPRESS)
                or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


class _ArgumentError(UsageError):
    """An argparse mistake; carries the usage line of the (sub)command it was made on."""

    def __init__(self, message: str, *, prog: str, usage: str) -> None:
        super().__init__(message, hint=f"see `{prog} --help`")
        self.usage = usage


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _ArgumentError(message, prog=self.prog, usage=self.format_usage())


def _examples(module: Any) -> str:
    lines = [line for line in getattr(module, "EXAMPLES", "").strip().splitlines()]
    return "examples:\n" + "\n".join(f"  {line}" for line in lines) if lines else ""


def _complete_parameter(prefix: str, **_: Any) -> list[str]:
    """argcomplete completer for ``--set``: parameter names, then ``NAME=`` and the default."""
    from sanav_replay.config import parameter_info

    name, eq, _value = prefix.partition("=")
    if eq:
        return [f"{p.name}={p.default}" for p in parameter_info() if p.name == name]
    return [f"{p.name}=" for p in parameter_info() if p.name.startswith(prefix)]


class _VersionAction(argparse.Action):
    """``--version``: the version, whether the planner kernels are compiled ahead of time, and how
    JPEG frames are decoded."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        from sanav_replay.planning import kernels
        from sanav_replay.vision import jpeg

        print(f"sanav-replay {__version__}\nplanner kernels: {kernels.status()}\nJPEG frames: {jpeg.status()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sanav", description=DESCRIPTION, epilog=EPILOG, formatter_class=_Formatter)
    parser.add_argument("--version", action=_VersionAction, help="show the version and how the planner kernels run and frames are decoded")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"sanav_replay.commands.{module_name}")
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP, formatter_class=_Formatter)
        module.add_arguments(cmd)
        cmd.epilog = "\n\n".join(t for t in (cmd.epilog, _examples(module)) if t) or None
        cmd.formatter_class = _Formatter
        for action in cmd._actions:
            if "--set" in action.option_strings:
                action.completer = _complete_parameter  # type: ignore[attr-defined]
                action.help = f"{action.help}; `sanav params` lists the names, defaults and ranges"
        cmd.set_defaults(_run=module.run)
    return parser


def _command_of(argv: Sequence[str]) -> str:
    return next((a for a in argv if a in COMMANDS), "")


def _report_error(err: SanavError, command: str, *, as_json: bool) -> None:
    if as_json:
        from sanav_replay.json_output import error_object, print_json

        print_json(error_object(err))
    elif isinstance(err, _ArgumentError):
        sys.stderr.write(err.usage)  # the usage line first, as argparse does
    print(f"sanav{' ' + command if command else ''}: error: {err}", file=sys.stderr)


PLANNING_COMMANDS = frozenset({"plan", "simulate", "record", "replay", "check", "stats", "demo"})
"""Commands that run the planner (and so its compiled kernels)."""


def _say_if_kernels_compile(command: str) -> None:
    from sanav_replay.planning import kernels

    if kernels.jit_is_cold():
        print(f"sanav {command}: compiling the planner kernels with numba (first run, ~20 s); "
              "`make kernels` or `python -m sanav_replay.planning.kernels` builds them once ahead of time",
              file=sys.stderr)


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """SIGTERM ends a command as Ctrl-C does (exit 130, outputs closed), in this process only: a
    forked worker that inherits the handler dies of the signal as it would have. The previous
    handler is back afterwards (``main`` called from a test)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pid = os.getpid()

    def handler(signum: int, _frame: Any) -> None:
        if os.getpid() != pid:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _say_corrupt_frames(command: str) -> None:
    """One line for every frame libjpeg warned about (their own lines were caught)."""
    if "sanav_replay.vision.c_warnings" not in sys.modules:
        return
    from sanav_replay.vision import c_warnings

    line = c_warnings.summary()
    if line is not None:
        print(f"sanav {command}: {line}", file=sys.stderr)
        c_warnings.reset()


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")  # our own errors say what failed; no C++ log lines
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # nor FFmpeg's (AV_LOG_QUIET, read when it starts)
    with _sigterm_interrupts():
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if "_ARGCOMPLETE" in os.environ:
        import argcomplete

        argcomplete.autocomplete(parser)
    command = _command_of(args_list)
    as_json = "--json" in args_list
    try:
        args = parser.parse_args(args_list)
        if command in PLANNING_COMMANDS and sys.stderr.isatty():
            _say_if_kernels_compile(command)
        code = int(args._run(args))
        _say_corrupt_frames(command)
        return code
    except SanavError as err:
        _report_error(err, command, as_json=as_json)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"sanav {command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (MemoryError, RecursionError) as err:  # the last net under the input limits
        err_ = SanavError(f"the input needs more {'memory' if isinstance(err, MemoryError) else 'nesting'} "
                          "than this process has", hint="it is damaged or hostile, or raise the limits "
                          "in docs/untrusted-input.md for a trusted file")
        _report_error(err_, command, as_json=as_json)
        return err_.exit_code
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
