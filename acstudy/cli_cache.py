"""``acstudy cache``: list and prune the user's shared design cache (design models, controller
and estimator designs), compiled libraries and computed values (``acstudy.paths.COMPUTED_FOLDERS``:
import scans, property tables, trim guesses); and the ``--design-cache``/``--no-shared-cache``
options of ``acstudy run`` and ``acstudy tune``."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from types import MappingProxyType

from acstudy.atomic import is_temp_name
from acstudy.cache import CHECKSUMS, LOCK_SUFFIX, file_lock
from acstudy.cli_help import CACHE_COMMANDS
from acstudy.paths import (COMPUTED_FOLDERS, DESIGN_CACHE_ENV, compiled_dir,
                           design_cache_dir, user_cache_dir)

EXIT_OK, EXIT_INVALID = 0, 2
#: the shared cache's folders and the kind of entry each holds
DESIGN_KINDS = MappingProxyType({"models": "model", "controllers": "controller",
                                 "estimators": "estimator"})
DAY = 86400.0  # s


@dataclass(frozen=True)
class CacheEntry:
    """One entry: kind "model", "controller", "estimator", "compiled" or "computed"; the
    component or library name (a computed value's: its folder) and the study that made it (""
    for a compiled library, a computed value or when unreadable); its key (a computed value's:
    its file name); size in bytes; created and last used as POSIX times (s)."""

    kind: str
    name: str
    study: str
    key: str
    size: int
    created: float
    last_used: float
    path: Path

    @property
    def lock(self) -> Path:
        return self.path.with_name(self.path.stem + LOCK_SUFFIX)


def _last_used(lock: Path, created: float) -> float:
    try:
        return max(lock.stat().st_mtime, created)
    except OSError:
        return created


def _design_entry(kind: str, directory: Path) -> CacheEntry:
    try:
        about = json.loads((directory / CHECKSUMS).read_text())
        name, study = str(about.get("name", "")), str(about.get("study", ""))
    except (OSError, ValueError, AttributeError):  # damaged: listed, so it can be pruned
        name, study = "", ""
    size = sum(p.stat().st_size for p in directory.rglob("*") if p.is_file())
    created = directory.stat().st_mtime
    return CacheEntry(kind, name, study, directory.name, size, created,
                      _last_used(directory.with_name(directory.name + LOCK_SUFFIX), created),
                      directory)


def cache_entries(designs: Path | None, compiled: Path,
                  computed: Path | None = None) -> list[CacheEntry]:
    """The entries of the shared design cache ``designs`` (None: none), of the compiled
    libraries in ``compiled`` and of the computed values in the ``COMPUTED_FOLDERS`` of
    ``computed`` (None: none), by kind and then last use (oldest first)."""
    found = []
    for folder, kind in DESIGN_KINDS.items():
        root = designs / folder if designs is not None else None
        if root is not None and root.is_dir():
            found += [_design_entry(kind, d) for d in root.iterdir()
                      if d.is_dir() and not is_temp_name(d.name)]
    if compiled.is_dir():
        for library in compiled.glob("*.so"):
            name, _, key = library.stem.rpartition("-")
            stat = library.stat()
            found.append(CacheEntry("compiled", name, "", key, stat.st_size, stat.st_mtime,
                                    _last_used(library.with_suffix(LOCK_SUFFIX),
                                               stat.st_mtime), library))
    for folder in COMPUTED_FOLDERS if computed is not None else ():
        root = computed / folder
        for file in sorted(root.iterdir()) if root.is_dir() else ():
            if file.is_file() and not is_temp_name(file.name) and file.suffix != LOCK_SUFFIX:
                stat = file.stat()
                found.append(CacheEntry("computed", folder, "", file.name, stat.st_size,
                                        stat.st_mtime, stat.st_mtime, file))
    order = [*DESIGN_KINDS.values(), "compiled", "computed"]
    return sorted(found, key=lambda e: (order.index(e.kind), e.last_used, e.name))


def remove_entry(entry: CacheEntry) -> bool:
    """Remove ``entry`` and its lock file; False (nothing removed) while another process holds
    its lock (it is being made, or is waited for)."""
    with file_lock(entry.lock, wait=False) as held:
        if not held:
            return False
        if entry.path.is_dir():
            shutil.rmtree(entry.path, ignore_errors=True)
        else:
            entry.path.unlink(missing_ok=True)
        try:
            entry.lock.unlink(missing_ok=True)
        except OSError:  # Windows keeps an open file: the empty lock file stays
            pass
    return True


def _remove_file(path: Path) -> bool:
    """Remove a computed value's file (written atomically, read without a lock: a process
    reading it meanwhile computes it again); False when it cannot be removed."""
    try:
        path.unlink(missing_ok=True)
    except OSError:
        return False
    return True


def _orphan_locks(designs: Path | None, compiled: Path) -> Iterator[Path]:
    """Lock files left without their entry (a design or build that failed)."""
    roots = [compiled] + ([designs / f for f in DESIGN_KINDS] if designs is not None else [])
    for root in roots:
        if root.is_dir():
            for lock in root.glob(f"*{LOCK_SUFFIX}"):
                stem = lock.name[:-len(LOCK_SUFFIX)]
                if not (root / stem).exists() and not (root / f"{stem}.so").exists():
                    yield lock


def _size(size: float) -> str:
    for unit in ("B", "kB", "MB"):
        if size < 1000:
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{size:.1f} GB"


def _when(posix: float) -> str:
    return datetime.fromtimestamp(posix).strftime("%Y-%m-%d %H:%M")


def _describe(e: CacheEntry) -> str:
    study = f" of {e.study}" if e.study else ""
    return f"{e.kind} {e.name or '(unreadable)'}{study} {e.key} ({_size(e.size)})"


def _entries(args) -> tuple[list[CacheEntry], Path | None, Path]:
    """The entries, the shared design cache (None: none) and the compiled libraries' folder."""
    with design_cache_option(args):
        designs, compiled = design_cache_dir(), compiled_dir()
    return cache_entries(designs, compiled, user_cache_dir()), designs, compiled


def _grouped(entries: list[CacheEntry]) -> list[tuple[str, ...]]:
    """Listing rows: one per entry, one per folder of computed values (its file count)."""
    rows = [(e.kind, e.name or "(unreadable)", e.study or "-", e.key, _size(e.size),
             _when(e.created), _when(e.last_used)) for e in entries if e.kind != "computed"]
    for folder in COMPUTED_FOLDERS:
        files = [e for e in entries if e.kind == "computed" and e.name == folder]
        if files:
            rows.append(("computed", folder, "-", f"{len(files)} files",
                         _size(sum(e.size for e in files)), _when(min(e.created for e in files)),
                         _when(max(e.last_used for e in files))))
    return rows


def cmd_list(args) -> int:
    entries, designs, compiled = _entries(args)
    if args.json:
        print(json.dumps([{
            "kind": e.kind, "name": e.name, "study": e.study, "key": e.key, "size": e.size,
            "created": datetime.fromtimestamp(e.created, timezone.utc).isoformat(),
            "last_used": datetime.fromtimestamp(e.last_used, timezone.utc).isoformat(),
            "path": str(e.path)} for e in entries], indent=2))
        return EXIT_OK
    header = ("kind", "name", "study", "key", "size", "created", "last used")
    rows = _grouped(entries)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
    where = (f"designs in {designs}" if designs is not None else
             f"no shared design cache (${DESIGN_CACHE_ENV}=off)")
    print(f"{len(entries)} entries, {_size(sum(e.size for e in entries))}: {where}, compiled "
          f"libraries in {compiled}")
    return EXIT_OK


def cmd_prune(args) -> int:
    if args.all == (args.older_than is not None):
        print("acstudy cache prune: give --older-than DAYS or --all (see acstudy cache prune "
              "--help)", file=sys.stderr)
        return EXIT_INVALID
    entries, designs, compiled = _entries(args)
    limit = None if args.all else time.time() - args.older_than * DAY
    chosen = [e for e in entries if limit is None or e.last_used < limit]
    removed, busy = [], []
    for entry in chosen:
        computed = entry.kind == "computed"  # told in one line per folder, below
        if args.dry_run:
            if not computed:
                print(f"would remove {_describe(entry)}")
        elif _remove_file(entry.path) if computed else remove_entry(entry):
            removed.append(entry)
            if not computed:
                print(f"removed {_describe(entry)}")
        else:
            busy.append(entry)
            print(f"kept {_describe(entry)}: "
                  + ("cannot be removed" if computed else "in use by another process"))
    for folder in COMPUTED_FOLDERS:
        files = [e for e in (chosen if args.dry_run else removed)
                 if e.kind == "computed" and e.name == folder]
        if files:
            print(f"{'would remove' if args.dry_run else 'removed'} computed {folder}: "
                  f"{len(files)} files ({_size(sum(e.size for e in files))}), remade when "
                  "needed")
    if not args.dry_run:
        for lock in _orphan_locks(designs, compiled):
            with file_lock(lock, wait=False) as held:
                if held:
                    try:
                        lock.unlink(missing_ok=True)
                    except OSError:  # Windows keeps an open file
                        pass
    done = chosen if args.dry_run else removed
    print(f"{'would remove' if args.dry_run else 'removed'} {len(done)} entries, "
          f"{_size(sum(e.size for e in done))}" + (f"; {len(busy)} in use kept" if busy else ""))
    return EXIT_OK


def _days(text: str) -> float:
    try:
        days = float(text)
    except ValueError:
        days = -1.0
    if not days >= 0:
        raise argparse.ArgumentTypeError(f"expected a number of days >= 0, got {text!r}")
    return days


def add_design_cache_options(parser: argparse.ArgumentParser) -> None:
    """``--design-cache DIR`` and ``--no-shared-cache`` (see ``design_cache_option``)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--design-cache", type=Path, metavar="DIR",
                       help=f"the shared design cache (default ${DESIGN_CACHE_ENV}, else the "
                            "user cache's designs/)")
    group.add_argument("--no-shared-cache", action="store_true",
                       help="keep designs in the results directory only (none shared)")


@contextmanager
def design_cache_option(args) -> Iterator[None]:
    """The block with ``$ACSTUDY_DESIGN_CACHE`` as ``args`` set it (workers started in it
    inherit it); restored after."""
    value = ("off" if getattr(args, "no_shared_cache", False) else
             None if getattr(args, "design_cache", None) is None else
             str(args.design_cache.resolve()))
    before = os.environ.get(DESIGN_CACHE_ENV)
    if value is not None:
        os.environ[DESIGN_CACHE_ENV] = value
    try:
        yield
    finally:
        if value is not None:
            if before is None:
                os.environ.pop(DESIGN_CACHE_ENV, None)
            else:
                os.environ[DESIGN_CACHE_ENV] = before


def add_cache_command(cache: argparse.ArgumentParser) -> None:
    """``cache list`` and ``cache prune`` under the ``cache`` command's parser."""
    sub = cache.add_subparsers(dest="cache_command", metavar="SUBCOMMAND")
    cache.set_defaults(func=lambda args: (cache.print_help(), EXIT_OK)[1])

    def subcommand(name: str) -> argparse.ArgumentParser:
        summary, epilog = CACHE_COMMANDS[name]
        parser = sub.add_parser(name, help=summary, epilog=epilog,
                                description=summary[0].upper() + summary[1:],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
        parser.add_argument("--design-cache", type=Path, metavar="DIR",
                            help=f"the shared design cache (default ${DESIGN_CACHE_ENV}, else "
                                 "the user cache's designs/)")
        return parser
    listing = subcommand("list")
    listing.add_argument("--json", action="store_true", help="machine-readable listing")
    listing.set_defaults(func=cmd_list)
    prune = subcommand("prune")
    prune.add_argument("--older-than", type=_days, metavar="DAYS",
                       help="remove the entries not used for DAYS days")
    prune.add_argument("--all", action="store_true", help="remove every entry")
    prune.add_argument("--dry-run", action="store_true",
                       help="only print what would be removed")
    prune.set_defaults(func=cmd_prune)
