"""One module per ``sanav`` subcommand, each with ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``."""
