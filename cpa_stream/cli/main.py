"""The ``cpa-stream`` entry point: one parser, one module per subcommand.

Each subcommand lives in ``cpa_stream/cli/<name>.py`` and exposes
``add_parser(subparsers) -> argparse.ArgumentParser`` and ``run(args) -> int``.
Modules are imported only when their command runs, so ``cpa-stream --help``
stays fast and a broken adapter cannot take down unrelated commands.
Exit status: see :mod:`cpa_stream.cli.contract` (0 whole input, 2 unusable input or
usage, 3 partial result with a one-line summary, 1 internal error).
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from ..errors import CpaError
from ..shutdown import sigterm_as_interrupt
from .contract import EPILOG, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_OK, check_output_paths

__all__ = ["main", "COMMANDS"]

#: subcommand name -> module under cpa_stream.cli (DESIGN §5 table order)
COMMANDS: dict[str, str] = {
    "demo": "demo",
    "watch": "watch",
    "replay": "replay",
    "record": "record",
    "simulate": "simulate",
    "assess": "assess",
    "mismatch": "mismatch",
    "validate": "validate",
    "inspect": "inspect",
    "status": "status",
}

__all__ += ["EXIT_OK", "EXIT_INTERNAL", "EXIT_BAD_INPUT"]


def _available() -> dict[str, object]:
    mods = {}
    for name, mod in COMMANDS.items():
        try:
            mods[name] = importlib.import_module(f"{__package__}.{mod}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.{mod}":
                raise
    return mods


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cpa-stream", description=__doc__.splitlines()[0], epilog=EPILOG)
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, mod in _available().items():
        p = mod.add_parser(sub)
        p.epilog = EPILOG if not p.epilog else f"{p.epilog}\n\n{EPILOG}"
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    sigterm_as_interrupt()  # commands that need their own SIGTERM handling install it later
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        check_output_paths(args)
        return int(args._run(args) or EXIT_OK)
    except CpaError as exc:
        print(f"cpa-stream {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"cpa-stream {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130
    except Exception:  # anything else is a bug: say so, keep the traceback for the report
        logging.getLogger(__name__).exception("internal error")
        print(f"cpa-stream {args.command}: internal error (a bug, exit {EXIT_INTERNAL}); the traceback is above",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
