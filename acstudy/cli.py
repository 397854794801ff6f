"""The ``acstudy`` command: run, tune, validate, schema, params, plugins, view, report, cache."""

from __future__ import annotations

import argparse
import gc
import importlib.util
import json
import os
import sys
import warnings
from pathlib import Path

from acstudy import __version__
from acstudy.cli_cache import add_cache_command, add_design_cache_options, design_cache_option
from acstudy.cli_help import COMMANDS, DESCRIPTION, EPILOG, STUDY_HELP
from acstudy.study import InputError

EXIT_OK, EXIT_RUN_FAILED, EXIT_INVALID = 0, 1, 2
EXIT_BROKEN_PLUGIN = 1  # `acstudy plugins`: some plugin is broken
#: s to wait for a Dask scheduler to answer before giving up
SCHEDULER_TIMEOUT = 3.0


def cmd_run(args) -> int:
    from acstudy.api import run
    from acstudy.results import ResultsBusy
    try:
        _check_run_arguments(args)
    except InputError as exc:
        print(exc, file=sys.stderr)
        return EXIT_INVALID
    from acstudy.progress import console_display
    display = console_display()
    try:
        with display, design_cache_option(args):
            results = run(args.study, args.output, jobs=args.jobs, scheduler=args.scheduler,
                          force=args.force, progress=display)
    except (InputError, ResultsBusy) as exc:
        print(exc, file=sys.stderr)
        return EXIT_INVALID
    except KeyboardInterrupt:
        print("interrupted: completed runs are kept; run again to resume", file=sys.stderr)
        return 130
    display.finish(results)
    return EXIT_RUN_FAILED if results.failed else EXIT_OK


def _check_run_arguments(args) -> None:
    """InputError unless the study file is readable TOML, the results directory can be
    written and the scheduler (if any) answers; the study itself is validated by the runner."""
    from acstudy.params import is_name
    from acstudy.study import parse_toml
    name = parse_toml(args.study).get("name")
    _check_output(args.output / name if is_name(name) else args.output)
    if args.scheduler is not None:
        from acstudy.dispatch import local_workers
        try:
            local = local_workers(args.scheduler)
        except ValueError as exc:
            raise InputError(args.scheduler, [("--scheduler", str(exc))]) from None
        if local is None:
            _check_scheduler(args.scheduler)
        elif importlib.util.find_spec("distributed") is None:
            raise InputError(args.scheduler, [("--scheduler", "needs the dask extra: pip "
                                                               "install 'acstudy[dask]'")])


def _check_output(target: Path) -> None:
    """The results directory ``target`` is (or can be created as) a writable directory."""
    def refuse(path: Path, message: str) -> InputError:
        return InputError(path, [("-o", message)])
    try:
        existing = next(p for p in (target, *target.parents) if p.exists() or p.is_symlink())
        if existing.is_symlink() and not existing.exists():
            raise refuse(existing, "is a broken or looping link")
        if not existing.is_dir():
            raise refuse(existing, "exists and is not a directory (results go to "
                                   "-o DIR/<study name>/)")
        root = getattr(os, "geteuid", lambda: -1)() == 0  # no geteuid on Windows
        protected = root and not existing.stat().st_mode & 0o222
        if protected or not os.access(existing, os.W_OK | os.X_OK):
            raise refuse(existing, "directory is not writable")
    except OSError as exc:
        raise refuse(target, f"cannot be used: {exc.strerror or exc}") from None


def _check_scheduler(address: str) -> None:
    """The Dask scheduler at ``address`` accepts a connection within SCHEDULER_TIMEOUT s and
    answers an identity request within as long again."""
    import asyncio

    def refuse(message: str) -> InputError:
        return InputError(address, [("--scheduler", message)])
    try:
        from distributed.comm import connect
    except ImportError:
        raise refuse("needs the dask extra: pip install 'acstudy[dask]'") from None

    async def identity():
        comm = await connect(address, timeout=SCHEDULER_TIMEOUT)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()
    bound = 2 * SCHEDULER_TIMEOUT  # connecting, then the identity exchange
    try:
        reply = asyncio.run(asyncio.wait_for(identity(), bound))
    except (TimeoutError, asyncio.TimeoutError):
        raise refuse(f"no Dask scheduler answered within {bound:g} s") from None
    except Exception as exc:
        raise refuse(f"cannot reach a Dask scheduler: {exc}") from None
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        raise refuse("the server that answered is not a Dask scheduler")


def cmd_tune(args) -> int:
    from acstudy.results import ResultsBusy
    from acstudy.tuner import TuningError, tune
    try:
        _check_run_arguments(args)
        with design_cache_option(args):
            tuning = tune(args.study, args.output, jobs=args.jobs, scheduler=args.scheduler,
                          progress=lambda message: print(message, flush=True))
    except (InputError, ResultsBusy) as exc:
        print(exc, file=sys.stderr)
        return EXIT_INVALID
    except TuningError as exc:
        print(f"acstudy tune: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except KeyboardInterrupt:
        print("interrupted: the controllers tuned so far are in the tuning folder",
              file=sys.stderr)
        return 130
    print(f"history and params files in {tuning.directory}")
    return EXIT_OK if all(t.feasible for t in tuning.tuned.values()) else EXIT_RUN_FAILED


def cmd_validate(args) -> int:
    from acstudy.api import validate
    try:
        runs = validate(args.study)
    except InputError as exc:
        print(exc, file=sys.stderr)
        return EXIT_INVALID
    print(f"{args.study}: valid, {len(runs)} runs")
    return EXIT_OK


def cmd_schema(args) -> int:
    from acstudy.describe import embed_components, study_schema
    from acstudy.plugins import default_registry
    print(json.dumps(embed_components(study_schema(), default_registry()), indent=2))
    return EXIT_OK


def cmd_params(args) -> int:
    from acstudy.describe import component_schema, find_components, params_text
    from acstudy.plugins import KINDS, default_registry
    registry = default_registry()
    kind = args.kind.replace("-", "_") if args.kind else None
    if kind is not None and kind not in KINDS:
        kinds = ", ".join(k.replace("_", "-") for k in KINDS)
        print(f"--kind {args.kind}: expected one of {kinds}", file=sys.stderr)
        return EXIT_INVALID
    found = find_components(registry, args.component, kind)
    if not found:
        import difflib
        names = sorted({c.name for c in registry.all() if kind in (None, c.kind)})
        close = difflib.get_close_matches(args.component, names, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        print(f"no component named {args.component!r} ({hint}installed: {', '.join(names)})",
              file=sys.stderr)
        return EXIT_INVALID
    if args.json:
        schemas = {}
        for c in found:
            defs: dict = {}
            schema = component_schema(c, defs)
            schema = {**schema, "$defs": defs} if defs else schema
            varying, _ = _varying_parameters(c)
            if varying:
                schema = {**schema, "parameters": [_parameter_json(p) for p in varying]}
            schemas[f"{c.kind}.{c.name}"] = schema
        print(json.dumps(schemas if len(found) > 1 else next(iter(schemas.values())), indent=2))
    else:
        print("\n\n".join(params_text(c) + _varying_text(c) for c in found))
    return EXIT_OK


def _varying_parameters(component) -> tuple[tuple, str]:
    """(the plant's varying parameters at its default params, why they are unknown): empty for
    another kind of component, a plant without them or one whose params need values."""
    if component.kind != "plant":
        return (), ""
    from pydantic import ValidationError
    try:
        model = component.params
        params = None if model is None else model()
    except ValidationError:
        return (), ""  # required params: no default plant to describe
    except Exception as exc:  # the params model does not import: params_text says so
        return (), f"{type(exc).__name__}: {exc}"
    try:
        return tuple(component.plant_signals(params).parameters), ""
    except Exception as exc:
        return (), f"{type(exc).__name__}: {exc}"


def _bound_json(value: float) -> float | None:
    import math
    return value if math.isfinite(value) else None


def _parameter_json(p) -> dict:
    return {"name": p.name, "unit": p.unit, "nominal": p.nominal, "lower": _bound_json(p.lower),
            "upper": _bound_json(p.upper), "description": p.description}


def _varying_text(component) -> str:
    """The varying-parameters table of ``acstudy params PLANT`` ('' without any)."""
    varying, error = _varying_parameters(component)
    if error:
        return f"\nvarying parameters unavailable: {error}"
    if not varying:
        return ""
    header = ("parameter", "unit", "nominal", "lower", "upper")
    rows = [(p.name, p.unit, f"{p.nominal:.6g}", f"{p.lower:.6g}", f"{p.upper:.6g}",
             p.description) for p in varying]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["", "", "varying parameters ([variants], [uncertainty]; nominal at the default "
             "params):"]
    for row in [header + ("description",), *rows]:
        lines.append(("  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  "
                      + row[-1]).rstrip())
    return "\n".join(lines)


def cmd_plugins(args) -> int:
    from acstudy.plugins import default_registry
    registry = default_registry()
    components = registry.all()
    if args.check:
        registry.check()
    if args.json:
        print(json.dumps({
            "components": [{"kind": c.kind, "name": c.name, "plugin": c.plugin,
                            "distribution": c.distribution, "version": c.version,
                            "summary": c.summary} for c in components
                           if (c.kind, c.name) not in registry.failed_components()],
            "broken": [{"plugin": b.plugin, "distribution": b.distribution,
                        "version": b.version, "error": b.error} for b in registry.broken],
        }, indent=2))
    else:
        _print_plugins(registry, components)
    return EXIT_BROKEN_PLUGIN if registry.broken else EXIT_OK


def _print_plugins(registry, components) -> None:
    from rich.console import Console
    from rich.table import Table
    table = Table("kind", "name", "distribution", "version", "summary")
    for c in components:
        if (c.kind, c.name) not in registry.failed_components():
            table.add_row(c.kind.replace("_", " "), c.name, c.distribution, c.version,
                          c.summary)
    console = Console(width=max(100, Console().width))
    console.print(table)
    for broken in registry.broken:
        console.print(f"[red]broken[/red] plugin {broken.plugin} ({broken.distribution} "
                      f"{broken.version}): {broken.error}", markup=True, highlight=False)


def cmd_view(args) -> int:
    from acstudy.viewer import NoDisplayError, serve_web, view

    def announce(url: str) -> None:
        print(f"Rerun web viewer: {url}\n(serving {args.path} on ports {args.port} and "
              f"{args.port + 1} of localhost; from another machine forward both, e.g. "
              f"ssh -L {args.port}:localhost:{args.port} -L {args.port + 1}:localhost:"
              f"{args.port + 1} HOST; Ctrl-C stops)", flush=True)
    try:
        if args.web:
            return serve_web(args.path, args.port, announce)
        return view(args.path)
    except (FileNotFoundError, NoDisplayError) as exc:
        print(exc, file=sys.stderr)
        return EXIT_INVALID
    except (OSError, RuntimeError) as exc:
        print(exc, file=sys.stderr)
        return EXIT_RUN_FAILED


def _port(text: str) -> int:
    port = int(text) if text.isdigit() else -1
    if not 1 <= port <= 65534:
        raise argparse.ArgumentTypeError(f"expected a port number 1-65534, got {text!r}")
    return port


def cmd_report(args) -> int:
    from acstudy.report import build_report
    from acstudy.results import ResultError, ResultsBusy, lock_results
    from acstudy.stored import load_manifest
    try:
        load_manifest(args.directory)  # before the lock: never create a directory here
        with lock_results(args.directory):
            path = build_report(args.directory)
    except (ResultError, ResultsBusy) as exc:
        print(exc, file=sys.stderr)
        return EXIT_INVALID
    print(path)
    return EXIT_OK


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line, exit 2."""

    def error(self, message: str):
        self.exit(EXIT_INVALID, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _jobs(text: str) -> int:
    try:
        jobs = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of worker processes, got "
                                         f"{text!r}") from None
    if jobs < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {jobs}")
    return jobs


def parser() -> argparse.ArgumentParser:
    top = _Parser(prog="acstudy", description=DESCRIPTION, epilog=EPILOG,
                  formatter_class=argparse.RawDescriptionHelpFormatter)
    top.add_argument("--version", action="version", version=f"acstudy {__version__}")
    sub = top.add_subparsers(dest="command", metavar="COMMAND")

    def command(name: str) -> argparse.ArgumentParser:
        summary, epilog = COMMANDS[name]
        return sub.add_parser(name, help=summary, description=summary[0].upper() + summary[1:],
                              epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter)
    def executed(name: str, output: str, scheduler: str) -> argparse.ArgumentParser:
        """A command that runs a study's runs: STUDY, -o, -j, --scheduler, the design cache."""
        parser = command(name)
        parser.usage = "%(prog)s [options] STUDY"
        parser.add_argument("study", type=Path, metavar="STUDY", help=STUDY_HELP)
        parser.add_argument("-o", "--output", type=Path, default=Path("results"), metavar="DIR",
                            help=f"results root: {output} (default: results)")
        parser.add_argument("-j", "--jobs", type=_jobs, default=1, metavar="N",
                            help="worker processes (>= 1, default 1)")
        parser.add_argument("--scheduler", metavar="ADDRESS",
                            help=f"Dask scheduler address tcp://HOST:PORT{scheduler}")
        add_design_cache_options(parser)
        return parser
    run = executed("run", "the study's results go to DIR/<study name>/",
                   " (runs go to that cluster), or local:N to start a local cluster of N "
                   "worker processes")
    run.add_argument("--force", action="store_true", help="rerun completed runs")
    run.set_defaults(func=cmd_run)
    tune = executed("tune", "the tuning goes to DIR/<study name>/tuning/",
                    ", or local:N: one local cluster of N workers for every generation (-j N "
                    "starts its workers for each)")
    tune.set_defaults(func=cmd_tune)
    validate = command("validate")
    validate.add_argument("study", type=Path, metavar="STUDY", help=STUDY_HELP)
    validate.set_defaults(func=cmd_validate)
    command("schema").set_defaults(func=cmd_schema)
    params = command("params")
    params.add_argument("component", help="component name, as listed by acstudy plugins")
    params.add_argument("--kind", help="plant, model-builder, estimator, controller, signal or "
                                       "metric (when several kinds share the name)")
    params.add_argument("--json", action="store_true", help="the params' JSON schema")
    params.set_defaults(func=cmd_params)
    plugins = command("plugins")
    plugins.add_argument("--json", action="store_true", help="machine-readable listing")
    plugins.add_argument("--check", action="store_true",
                         help="also import every component's code (factory, params)")
    plugins.set_defaults(func=cmd_plugins)
    view = command("view")
    view.add_argument("path", type=Path, help="a results directory or an .rrd file")
    view.add_argument("--web", action="store_true",
                      help="serve the Rerun web viewer on localhost instead (until Ctrl-C)")
    view.add_argument("--port", type=_port, default=9090,
                      help="with --web: the web viewer's port N; the data goes on N+1 "
                           "(default 9090)")
    view.set_defaults(func=cmd_view)
    report = command("report")
    report.add_argument("directory", type=Path,
                        help="a study's results directory, e.g. results/lti-demo")
    report.set_defaults(func=cmd_report)
    add_cache_command(command("cache"))
    return top


def main(argv: list[str] | None = None) -> int:
    top = parser()
    args = top.parse_args(argv)
    if args.command is None:  # plain `acstudy`: the help, as a success
        top.print_help()
        return EXIT_OK
    with warnings.catch_warnings():  # a user-facing warning is one line, no source location
        warnings.simplefilter("always", FutureWarning)
        warnings.showwarning = _show_warning
        try:
            return args.func(args)
        except OSError as exc:  # a full disk, a directory we may not write: one line, no traceback
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"acstudy {args.command}: {where}{exc.strerror or exc}", file=sys.stderr)
            return EXIT_RUN_FAILED


def console() -> int:
    """The ``acstudy`` command: :func:`main`, then every object left frozen (``gc.freeze``) for
    the process's exit, whose collections would otherwise scan them all (a study's report
    figures and designs: 0.8 s measured after a report)."""
    code = main()
    gc.freeze()
    return code


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(console())
