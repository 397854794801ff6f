"""The ``acstudy`` command's help: its description, and each subcommand's help line and
examples."""

from types import MappingProxyType

DESCRIPTION = """\
Comparative studies of automotive air-conditioning control: a study file (TOML) declares a
plant, design models, controllers and scenarios; acstudy runs every controller x scenario x
variant x seed in closed loop and writes metrics, a report and a Rerun recording."""
EPILOG = """\
examples:
  acstudy run studies/lti-demo.toml         run a study into results/lti-demo/
  acstudy validate studies/lti-demo.toml    check a study file without running it
  acstudy COMMAND --help                    one command's options and examples"""
STUDY_HELP = "the study file (TOML, see README.md), e.g. studies/lti-demo.toml"
#: per subcommand: (help line, the end of its --help: examples)
COMMANDS = MappingProxyType({
    "run": ("run a study", """\
examples:
  acstudy run studies/lti-demo.toml
      results in results/lti-demo/ (report.md, metrics.parquet, recording.rrd)
  acstudy run studies/paper-global-tracking.toml -o /tmp/out -j 2
      two worker processes, results in /tmp/out/paper-global-tracking/

exit codes: 0 every run ok; 1 some run failed (the others finish and are written); 2
invalid study or argument, or results directory in use (nothing is run); 130 interrupted"""),
    "tune": ("tune the controllers a study's [tune] section declares", """\
examples:
  acstudy tune studies/lti-tune.toml
      params files and history in results/lti-tune/tuning/
  acstudy tune studies/lti-tune.toml --scheduler local:2
      each generation's candidates on a local Dask cluster of two workers

exit codes: 0 every controller tuned; 1 some controller has no candidate meeting the
constraints; 2 invalid study or argument, or results directory in use; 130 interrupted"""),
    "validate": ("check a study file (exit 0 or 2)", """\
example:
  acstudy validate studies/lti-demo.toml
      prints "studies/lti-demo.toml: valid, 8 runs", or each error as FILE: key.path: message"""),
    "schema": ("print the study file's JSON schema", """\
example:
  acstudy schema > study-schema.json
      the schema with every installed component's params, for an editor"""),
    "params": ("one component's params: types, units, defaults (a plant's varying "
               "parameters too)", """\
examples:
  acstudy params pid
      the PID controller's params
  acstudy params vcc-mbm --json
      the A/C plant's params as JSON schema, with its varying parameters"""),
    "plugins": ("list every plugin component (exit 1 if a plugin is broken)", """\
examples:
  acstudy plugins
      kind, name, distribution, version and summary of every component
  acstudy plugins --check --json
      also import every component's code; machine-readable"""),
    "view": ("open the Rerun viewer on a result", """\
examples:
  acstudy view results/lti-demo
      the native viewer on the study's recording
  acstudy view results/lti-demo --web --port 9090
      the web viewer on localhost:9090 (until Ctrl-C)"""),
    "report": ("rebuild report.md from stored results", """\
example:
  acstudy report results/lti-demo
      rewrites results/lti-demo/report.md and figures/, prints the report's path"""),

    "cache": ("list or prune the designs every study shares and the compiled libraries", """\
The shared design cache (the user cache's designs/, or $ACSTUDY_DESIGN_CACHE) holds the design
models and controller and estimator designs of every study run by this user, keyed by their
declaration, the designs they need and the code: a study declaring a design another one made
loads it. Each results directory keeps its own copy of the designs it used, so pruning never
breaks a result. Compiled libraries (compiled/) are built once per machine and version.

examples:
  acstudy cache list
      kind, name, study, key, size, created and last use of every entry
  acstudy cache prune --older-than 30 --dry-run
      what removing the entries unused for 30 days would remove"""),
})
#: per ``acstudy cache`` subcommand: (help line, the end of its --help: examples)
CACHE_COMMANDS = MappingProxyType({
    "list": ("list the shared designs, the compiled libraries and the computed values",
             """\
examples:
  acstudy cache list
      one line per entry: kind (model, controller, estimator, compiled), name, study, key,
      size, created, last used (oldest first); then one line per folder of computed values
      (import scans, property tables, trim guesses: kind computed, the file count as key)
  acstudy cache list --json
      machine-readable, with each entry's path"""),
    "prune": ("remove shared designs, compiled libraries and computed values", """\
examples:
  acstudy cache prune --older-than 30
      remove the entries not used for 30 days (a study that needs one makes it again)
  acstudy cache prune --all --dry-run
      print what removing every entry would remove, remove nothing

An entry another process is making or waiting for is kept. Results directories keep their own
copies of their designs: pruning never breaks acstudy.load or Results.controller."""),
})
