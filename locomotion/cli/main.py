"""`locomotion`: key times, loop cycles, timing transfer and path synthesis of BVH walks.

The library's commands are in `commands.py` and `remote.py`; other packages add theirs (the
service's `serve` and `worker`) through the entry-point group `locomotion.commands`.

Exit codes: 0 success, 1 a clear error on stderr (bad input, impossible request), 2 bad usage
(or a command whose package is not installed).
A clip argument of `-` reads standard input and `-o -` writes standard output; an existing
output file is kept unless --force is given; --quiet silences progress and status lines.
"""
from __future__ import annotations

import argparse
import sys
from importlib.metadata import EntryPoint, PackageNotFoundError, entry_points, version
from pathlib import Path

from locomotion.cli import commands, remote
from locomotion.cli.common import CliError, UsageError
from locomotion.errors import BvhError, LocomotionError

PLUGIN_GROUP = "locomotion.commands"
# Commands another package provides, and the extra that installs it: without it they say so.
PLUGIN_EXTRAS = {"serve": "service", "worker": "service"}


class MissingExtra(CliError):
    """A command whose package is not installed: exits with 2, as an unknown command does."""


def _version() -> str:
    try:
        return version("locomotion")
    except PackageNotFoundError:  # a source tree that is not installed
        return "0.0.0"


def _common() -> argparse.ArgumentParser:
    """Options every command takes."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no status lines")
    return common


def _unavailable(subparsers, name: str, summary: str, error: CliError) -> None:
    """A command that only says why it cannot run: it takes any arguments (even --help) and raises `error`."""
    # No prefix characters: every argument, options included, goes to `ignored` instead of being refused.
    p = subparsers.add_parser(name, help=summary, add_help=False, prefix_chars="\0")
    p.add_argument("ignored", nargs="*", help="not read: the command cannot run here")
    p.set_defaults(func=_fail, failure=error)


def _fail(args) -> None:
    raise args.failure


def _load(point: EntryPoint):
    """The hook of an entry point. ImportError when its module lies outside its own top-level package:
    another distribution's module of the same name came first on the path and the two would mix."""
    hook = point.load()
    module, top = sys.modules[point.module], sys.modules[point.module.split(".")[0]]
    where = Path(getattr(module, "__file__", None) or ".").resolve()
    homes = [Path(home).resolve() for home in getattr(top, "__path__", [])]
    if module is not top and not any(where.is_relative_to(home) for home in homes):
        raise ImportError(f"{point.module} comes from {where}, outside the package `{top.__name__}`")
    return hook


def _load_error(point: EntryPoint, error: Exception) -> CliError:
    """Why a command's hook did not load, naming the package that registered it and, for an import
    error, where its top-level module came from (another distribution's module of the same name)."""
    registered = f"{point.dist.name} {point.dist.version}" if point.dist else "an installed package"
    top = sys.modules.get(point.module.split(".")[0])
    found = getattr(top, "__file__", None) or list(getattr(top, "__path__", []))
    where = f" (`{top.__name__}` here is {found}: is another package using the name?)" \
        if isinstance(error, ImportError) and top is not None else ""
    return CliError(f"cannot load {point.value}, registered by {registered}: {error}{where}")


def _plugin_commands(subparsers, parents) -> None:
    """The commands of the entry-point group `locomotion.commands`: each hook `add_<name>(subparsers,
    parents)` registers its own sub-parser. A hook that does not load becomes a command that says why
    (the other commands still work); a name of PLUGIN_EXTRAS that no package provides says what to install."""
    for point in sorted(entry_points(group=PLUGIN_GROUP), key=lambda point: point.name):
        if point.name in subparsers.choices:  # a command of the library, or the same hook found twice
            continue
        try:
            hook = _load(point)
        except Exception as error:  # whatever a broken plugin raises, the other commands must still run
            _unavailable(subparsers, point.name, "(cannot be loaded: run it to see why)", _load_error(point, error))
        else:
            hook(subparsers, parents)
    for name, extra in PLUGIN_EXTRAS.items():
        if name not in subparsers.choices:
            install = f"pip install 'locomotion[{extra}]'"
            _unavailable(subparsers, name, f"(not installed: {install})",
                         MissingExtra(f"locomotion {name} needs the {extra}: {install}"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="locomotion", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}",
                        help="print the version and exit")
    subparsers = parser.add_subparsers(dest="command", required=True)
    parents = [_common()]
    for add in (*commands.COMMANDS, remote.add_remote, _plugin_commands):
        add(subparsers, parents)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except UsageError as error:
        command = " ".join(filter(None, [args.command, getattr(args, "remote_command", None)]))
        print(f"usage error: locomotion {command}: {error} (see locomotion {command} --help)", file=sys.stderr)
        return 2
    except MissingExtra as error:
        print(error, file=sys.stderr)
        return 2
    except (CliError, LocomotionError, BvhError, OSError) as error:
        print(f"locomotion {args.command}: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
