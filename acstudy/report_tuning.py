"""The study report's tuning section: which scenarios trained the tuned controllers and which
are ranked, and what ``acstudy tune`` chose (from ``tuning/summary.json``)."""

from __future__ import annotations

import json
from pathlib import Path

from acstudy.tables import markdown_table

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
            "_relative") else ""))
    lines = ["", "## Tuning", "",
             f"{_names(tune['parameters'])} tuned by `acstudy tune` on the training scenarios "
             f"{_names(tune['scenarios'])} (seeds {', '.join(map(str, tune['seeds']))}), "
             f"held out from the scenarios ranked here ({_names(ranked)}): objective J on the "
             "training runs (relative to the baseline), "
             + (f"constraints on every training run: {'; '.join(bounds)}; " if bounds else "")
             + f"at most {tune['budget']} evaluations each ({tune['optimizer']}, seeded by "
             "the study seed; docs/tuning.md)."]
    path = Path(result_dir) / SUMMARY
    if not path.is_file():
        return lines + ["", f"No tuning in this results directory (`{SUMMARY}` missing): the "
                            "controllers run with their declared params."]
    summary = json.loads(path.read_text(encoding="utf-8"))
    controllers = declaration.get("controllers", {})
    rows = []
    for name, t in summary["controllers"].items():
        values = ", ".join(f"{k} = {v:.4g}" for k, v in t["params"].items()) or "—"
        used = controllers.get(name, {}).get("params_file")
        rows.append([f"`{name}`", "—" if t["J"] is None else f"{t['J']:.3f}",
                     str(t["evaluations"]), values,
                     f"`{used}`" if used else "not included"])
    return lines + ["", markdown_table(
        ["controller", "J (training)", "evaluations", "chosen", "params file"], rows,
        ["l", "r", "r", "l", "l"]),
        "", "Every evaluation: `tuning/history.parquet` (and `.csv`)."]
