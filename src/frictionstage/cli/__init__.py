"""Command-line tool: a thin layer over the library that only parses and prints.

Every command builds a :class:`~frictionstage.problem.Problem` the same way, lowest
precedence first: a problem file (``--params FILE.toml``: ``preset``, ``[parameters]``,
``[model]``, ``[drive]``, ``[solver]``), then ``--preset`` (which replaces the file's
``preset``, the base its sections sit on), then ``--set`` and the other flags.  A field
given twice on one level with different values is refused, naming both.  Every command
that writes an output folder writes the problem it ran into it as ``problem.toml``, so a
run can be repeated from its own output (``simulate --params OUT/problem.toml``).  Every
bad input ends in a one-line message naming the field and the reason, and exit code 2.
"""

from __future__ import annotations

import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path

from frictionstage.cli.loop import _cmd_move, _cmd_track
from frictionstage.cli.parser import EXIT_FAILURE, EXIT_INPUT, _build_parser
from frictionstage.cli.problemargs import load_problem_args
from frictionstage.cli.runs import _cmd_bondgraph, _cmd_reproduce, _cmd_simulate
from frictionstage.cli.tools import (
    _cmd_analyze,
    _cmd_datasheet,
    _cmd_export_fmu,
    _cmd_fit,
    _cmd_study,
    _cmd_warmup,
)
from frictionstage.params import ParameterError

__all__ = ["main", "load_problem_args", "EXIT_INPUT", "EXIT_FAILURE"]

_FILE_FLAGS = ("--params", "--plant-params")


def _preload_plugins(argv: Sequence[str]) -> None:
    """Import the plugins that the command line names before its parser is built, so that
    their laws and drives are choices of its flags: ``--plugin`` values (against the working
    folder) and the ``plugins`` of the problem and study files it names (against each
    file's folder).  A file that cannot be read is left for the command to report."""
    from frictionstage.plugins import load

    files: list[str] = []
    for i, arg in enumerate(argv):
        flag, eq, value = arg.partition("=")
        if flag == "--plugin" or flag in _FILE_FLAGS:
            if not eq:
                if i + 1 >= len(argv):
                    continue
                value = argv[i + 1]
            if flag == "--plugin":
                load([value], source="--plugin")
            else:
                files.append(value)
    if len(argv) > 1 and argv[0] == "study":
        files.extend(a for a in argv[1:2] if not a.startswith("-"))
    for name in files:
        path = Path(name)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8-sig"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            continue
        where = f"{name!r}: plugins"
        for table in (data, data.get("problem")):
            if isinstance(table, dict) and "plugins" in table:
                load(table["plugins"], path.parent, source=where)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``frictionstage`` console script."""
    from frictionstage.outputs import Terminated, install_signal_handlers

    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        _preload_plugins(argv)
    except ParameterError as exc:
        command = next((a for a in argv if not a.startswith("-")), "")
        print(f"frictionstage {command}: error: {exc}".replace("  ", " "), file=sys.stderr)
        return EXIT_INPUT
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (or --help): its one-line message is printed
        return exc.code if isinstance(exc.code, int) else EXIT_INPUT
    handlers = {
        "simulate": _cmd_simulate,
        "reproduce": _cmd_reproduce,
        "move": _cmd_move,
        "track": _cmd_track,
        "analyze": _cmd_analyze,
        "export-fmu": _cmd_export_fmu,
        "bondgraph": _cmd_bondgraph,
        "study": _cmd_study,
        "warmup": _cmd_warmup,
        "datasheet": _cmd_datasheet,
        "fit": _cmd_fit,
    }
    restore = install_signal_handlers()
    try:
        return handlers[args.command](args)
    except ParameterError as exc:
        print(f"frictionstage {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError) as exc:
        # a path given on the command line or in a file that no check caught: still the
        # input's fault, in one line naming the path
        where = f" {str(exc.filename)!r}" if exc.filename else ""
        print(f"frictionstage {args.command}: error:{where} {exc.strerror}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"frictionstage {args.command}: interrupted; no output written", file=sys.stderr)
        return 130
    except Terminated as exc:
        print(f"frictionstage {args.command}: {exc}; no output written", file=sys.stderr)
        return exc.code if isinstance(exc.code, int) else 143
    except Exception as exc:  # a one-line message, never a traceback
        from frictionstage.simulate import SimulationError

        kind = "simulation failed" if isinstance(exc, SimulationError) else "failed"
        print(f"frictionstage {args.command}: {kind}: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        restore()
