"""The study report's tuning section: which scenarios trained the tuned controllers and which
are ranked, and what ``acstudy tune`` chose (from ``tuning/summary.json``, or, where the results
directory holds no tuning, from the ``[tuning]`` records of the params files the study includes,
with the history a tuning folder copied beside them left as ``history.csv``)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from acstudy.tables import markdown_table
from acstudy.tuning import INCLUDED_DIR, PARAMS_TABLE, RECORD_TABLE

SUMMARY = Path("tuning") / "summary.json"


def _names(names) -> str:
    return ", ".join(f"`{n}`" for n in names)


def tuning_section(result_dir: Path, manifest: dict, declaration: dict) -> list[str]:
    """Markdown lines; [] for a study without ``[tune]``."""
    tune = declaration.get("tune")
    if not tune:
        return []
    ranked = list(manifest.get("scenarios", {}))
    bounds = []
    for c in tune.get("constraints", []):
        key = next(k for k in ("min", "max", "min_relative", "max_relative") if k in c)
        what = c["metric"] + (f" of {c['signal']}" if c.get("signal") else "")
        op = ">=" if key.startswith("min") else "<="
        bounds.append(f"{what} {op} {c[key]:g}" + (" x the baseline's" if key.endswith(
            "_relative") else "") + (f" on {_names(c['scenarios'])}" if c.get("scenarios")
                                     else ""))
    lines = ["", "## Tuning", "",
             f"{_names(tune['parameters'])} tuned by `acstudy tune` on the training scenarios "
             f"{_names(tune['scenarios'])} (seeds {', '.join(map(str, tune['seeds']))}), "
             f"held out from the scenarios ranked here ({_names(ranked)}): objective J on the "
             "training runs (relative to the baseline), "
             + (f"constraints on every training run (or on those named): {'; '.join(bounds)}; "
                if bounds else "")
             + f"at most {tune['budget']} evaluations each ({tune['optimizer']}, seeded by "
             "the study seed; docs/tuning.md)."]
    path = Path(result_dir) / SUMMARY
    controllers = declaration.get("controllers", {})
    if path.is_file():
        tuned = json.loads(path.read_text(encoding="utf-8"))["controllers"]
        history = "`tuning/history.parquet` (and `.csv`)"
    else:
        tuned, history = _included(Path(result_dir), manifest, controllers,
                                   tune["parameters"])
        if not tuned:
            return lines + ["", f"No tuning in this results directory (`{SUMMARY}` missing): "
                                "the controllers run with their declared params."]
        lines += ["", f"No tuning in this results directory (`{SUMMARY}` missing): the "
                      "chosen values are the included params files' records."]
    rows = []
    for name, t in tuned.items():
        values = ", ".join(f"{k} = {v:.4g}" for k, v in t["params"].items()) or "—"
        used = controllers.get(name, {}).get("params_file")
        rows.append([f"`{name}`", "—" if t["J"] is None else f"{t['J']:.3f}",
                     str(t["evaluations"]), values,
                     f"`{used}`" if used else "not included"])
    none = "none recorded (e.g. no candidate met the constraints): its declared params"
    rows += [[f"`{name}`", "—", "—", none, "not included"]
             for name in tune["parameters"] if name not in tuned]
    return lines + ["", markdown_table(
        ["controller", "J (training)", "evaluations", "chosen", "params file"], rows,
        ["l", "r", "r", "l", "l"])] + (["", f"Every evaluation: {history}."] if history else [])


def _included(result_dir: Path, manifest: dict, controllers: dict,
              parameters: dict) -> tuple[dict, str]:
    """Per tuned controller whose params file holds a ``[tuning]`` record: its J, evaluations
    and values; and the history beside those files (``history.csv``), as a sentence part or
    "": the copy the results hold (``INCLUDED_DIR``, ``acstudy.records.copy_included``), else the
    file beside the study file."""
    study_dir = Path(manifest.get("study_file", "")).parent
    tuned, folders = {}, set()
    for name in parameters:
        file = controllers.get(name, {}).get("params_file")
        try:
            data = tomllib.loads((study_dir / file).read_text(encoding="utf-8")) if file else {}
        except (OSError, tomllib.TOMLDecodeError):
            continue
        record = data.get(RECORD_TABLE)
        if isinstance(record, dict) and record.get("controller") == name:
            tuned[name] = {"J": record.get("J"), "evaluations": record.get("evaluations", 0),
                           "params": data.get(PARAMS_TABLE, {})}
            folders.add(Path(file).parent)
    found = []
    for folder in sorted(folders):
        if (result_dir / INCLUDED_DIR / folder / "history.csv").is_file():
            found.append(f"`{Path(INCLUDED_DIR) / folder / 'history.csv'}` in these results")
        elif (study_dir / folder / "history.csv").is_file():
            found.append(f"`{folder / 'history.csv'}` beside the study file")
    return tuned, ", ".join(found)
