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

from cpa_stream.cli.contract import EPILOG, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_OK, check_output_paths
from cpa_stream.errors import CpaError
from cpa_stream.stream.shutdown import sigterm_as_interrupt

__all__ = ["main", "COMMANDS"]

#: subcommand -> (module under cpa_stream.cli, one line for the top-level help), in the README's table order
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "simulated plant -> embedded loopback Zenoh -> pipeline -> demo.rrd, with a summary"),
    "watch": ("watch", "attach to a live Zenoh bus and assess the configured loops"),
    "record": ("record", "historian recorder: every sample on a Zenoh key expression into MCAP"),
    "replay": ("replay", "an MCAP log through the same pipeline (or back onto Zenoh)"),
    "assess": ("assess", "batch assessment of a data file (CSV, whitespace, Parquet, MCAP)"),
    "simulate": ("simulate", "closed-loop scenarios to MCAP and/or Zenoh"),
    "mismatch": ("mismatch", "find, name, add and shrink model-plant mismatch on held-out data"),
    "validate": ("validate", "Monte Carlo coverage of the interval methods against the known truth"),
    "inspect": ("inspect", "read .rrd recordings back: windows x indices with intervals"),
    "snapshot": ("snapshot", "a recording's tabs as PNG pictures, seen in Rerun's web viewer"),
    "area": ("area", "one plant area of a large recording as a recording of its own"),
    "info": ("info", "what a log or a data file holds: topics, counts, time range, sample time"),
    "init": ("init", "write a loop configuration stub from a log or a data file"),
    "status": ("status", "every configured loop on the bus, its worker, last window and state"),
}

DESCRIPTION = """cpa-stream: control-loop performance assessment with honest intervals.

Harris index and settling time with bootstrap bias, standard error and confidence
intervals, per sliding window, on a live Zenoh bus or recorded MCAP logs, with
model-plant mismatch diagnosis; results go to Rerun recordings and JSON.
Run 'cpa-stream COMMAND --help' for a command's options."""

__all__ += ["EXIT_OK", "EXIT_INTERNAL", "EXIT_BAD_INPUT"]


def _command_in(argv: list[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word that is one), or None."""
    return next((a for a in argv if a in COMMANDS), None)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported (all of them when None), so that
    ``cpa-stream --help`` and argument errors load no numerical stack."""
    parser = argparse.ArgumentParser(prog="cpa-stream", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, summary) in COMMANDS.items():
        if command is None or name == command:
            mod = importlib.import_module(f"{__package__}.{module}")
            p = mod.add_parser(sub)
            p.epilog = EPILOG if not p.epilog else f"{p.epilog}\n\n{EPILOG}"
            p.set_defaults(_run=mod.run)
        else:
            sub.add_parser(name, help=summary, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    sigterm_as_interrupt()  # commands that need their own SIGTERM handling install it later
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_in(argv)
    parser = build_parser(command or "")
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
