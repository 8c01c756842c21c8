"""One module per `nao-lab` subcommand; each has ``add_parser(subparsers)`` and ``run(args)``."""
