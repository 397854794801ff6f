"""What a study leaves in its results directory besides the traces: run records (one JSON per
run, the reason of a failure included), and the summary written after every run: metrics table,
variants table, manifest and the resolved declaration."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import tomli_w

from acstudy.atomic import atomic_path, atomic_write_text, file_digest
from acstudy.cache import result_path
from acstudy.execute import base_record
from acstudy.metrics import COLUMNS, relative_table
from acstudy.plugins import Registry
from acstudy.results import (package_versions, read_json, read_run_trace, write_json,
                             write_metrics, write_parquet)
from acstudy.study import RunSpec
from acstudy.tuning import INCLUDED_DIR
from acstudy.variants import GROUPS
from acstudy.workspace import Workspace

MANIFEST_RUN_KEYS = ("run_id", "controller", "scenario", "variant", "seed", "status", "reason",
                     "failed_at", "trace", "design", "design_digest", "partition")


def complete_record(ws: Workspace, spec: RunSpec, out_dir: Path) -> dict[str, Any] | None:
    """The stored record of ``spec`` if its trace is current (same run hash, status ok) and
    undamaged (the SHA-256 recorded when it was written), with its metrics recomputed from the
    stored trace when the metric set changed; else None (also for an unreadable record, or one
    whose trace path leaves the results directory)."""
    record_path = result_path(out_dir, "runs", f"{spec.run_id}.json")
    try:
        record = read_json(record_path)
        if record.get("hash") != ws.run_hash(spec) or record.get("status") != "ok" or \
                file_digest(result_path(out_dir, record["trace"])) != record["trace_sha256"]:
            return None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    if record.get("metrics_hash") == ws.metrics_hash():
        return record
    trace = read_run_trace(out_dir / record["trace"])
    if trace is None:  # written before traces carried what metrics need: simulate again
        return None
    try:
        record["metrics"] = ws.metrics(trace)
    except Exception as exc:
        record.update(status="failed", reason=f"metrics failed: {exc}", metrics=[])
    record["metrics_hash"] = ws.metrics_hash()
    write_json(record_path, record)
    return record


def failed_record(ws: Workspace, spec: RunSpec, reason: str, out_dir: Path) -> dict[str, Any]:
    """Record (and write) ``spec`` as failed before it ran."""
    record = base_record(ws, spec) | {"trace": None, "status": "failed", "reason": reason,
                                      "failed_at": None, "metrics": []}
    write_json(result_path(out_dir, "runs", f"{spec.run_id}.json"), record)
    return record


def variants_table(ws: Workspace) -> pd.DataFrame:
    """One row per variant the study runs: name, kind, and one column per varied quantity
    (``plant.NAME``, ``disturbances.NAME``, ``bias.NAME``; NaN where a variant keeps it), and
    one text column ``plant_params.KEY`` per plant param a variant sets (JSON; None where
    a variant keeps the study's)."""
    names = list(dict.fromkeys(spec.variant for spec in ws.study.runs))
    rows = []
    for name in names:
        variant = ws.variants[name]
        row: dict[str, Any] = {"variant": name, "kind": variant.kind}
        for group in GROUPS:
            row.update({f"{group}.{k}": v for k, v in getattr(variant, group).items()})
        row.update({f"plant_params.{k}": json.dumps(v)
                    for k, v in variant.plant_params.items()})
        rows.append(row)
    return pd.DataFrame(rows)


def write_summary(ws: Workspace, records: list[dict[str, Any]], registry: Registry,
                  out_dir: Path) -> None:
    """metrics.parquet/csv, variants.parquet, study.toml and manifest.json from the records."""
    rows = [{"run_id": r["run_id"], "controller": r["controller"], "scenario": r["scenario"],
             "variant": r.get("variant", "nominal"), "seed": r["seed"], **m}
            for r in records for m in r["metrics"]]
    table = pd.DataFrame(rows, columns=[c for c in COLUMNS if c != "relative"])
    table["seed"] = table["seed"].astype("int64")
    table["value"] = table["value"].astype("float64")
    table = relative_table(table, ws.study.baseline, ws.study.decl.index)
    write_metrics(out_dir, table)
    write_parquet(out_dir / "variants.parquet",
                  pa.Table.from_pandas(variants_table(ws), preserve_index=False))
    decl = ws.study.decl
    distributions = {c.distribution for c in registry.all()}
    used = dict.fromkeys(spec.variant for spec in ws.study.runs)
    manifest = {
        "study": decl.name,
        "study_file": str(ws.study.path),
        "baseline": ws.study.baseline,
        "controllers": list(decl.run.controllers or decl.controllers),
        "scenarios": {name: {"tracked": list(s.references), "duration": s.duration,
                             "sample_time": s.sample_time}
                      for name, s in decl.scenarios.items()
                      if name in (decl.run.scenarios or decl.scenarios)},
        "variants": {name: ws.variants[name].record() for name in used},
        "design_on": {name: c.design_on for name, c in decl.controllers.items()},
        "runs": [{k: r.get(k) for k in MANIFEST_RUN_KEYS} for r in records],
        "versions": package_versions(distributions),
        "hashes": {"study_file": hashlib.sha256(ws.study.path.read_bytes()).hexdigest(),
                   "models": ws.model_keys,
                   "runs": {r["run_id"]: r["hash"] for r in records}},
    }
    atomic_write_text(out_dir / "study.toml", tomli_w.dumps(_toml_safe(ws.resolved)))
    copy_included(ws, out_dir)
    write_json(out_dir / "manifest.json", manifest)


def copy_included(ws: Workspace, out_dir: Path) -> None:
    """Copy each controller's ``params_file`` and a ``history.csv`` beside it (what ``acstudy
    tune`` left) into ``out_dir/included/``, at its path relative to the study file, so the
    results hold the chosen params and their tuning history."""
    study_dir = ws.study.path.resolve().parent
    for comp in ws.study.decl.controllers.values():
        if comp.params_file is None:
            continue
        source = (study_dir / comp.params_file).resolve()
        try:
            relative = source.relative_to(study_dir)
        except ValueError:  # outside the study's folder: kept by name
            relative = Path(source.name)
        for path, target in ((source, relative), (source.parent / "history.csv",
                                                  relative.parent / "history.csv")):
            if path.is_file():
                with atomic_path(out_dir / INCLUDED_DIR / target) as tmp:
                    shutil.copyfile(path, tmp)


def outputs_stamp(out_dir: Path, registry: Registry) -> str:
    """Hash of what the recording and the report are made from: manifest, metrics, model
    report parts, and the code that writes them."""
    digest = hashlib.sha256(registry.modules_fingerprint("acstudy.report",
                                                         "acstudy.traces").encode())
    for path in [out_dir / "manifest.json", out_dir / "metrics.csv",
                 *sorted((out_dir / "models").glob("*.md"))]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _toml_safe(value: Any) -> Any:
    """Drop None (TOML has no null) and turn tuples into lists, recursively."""
    if isinstance(value, dict):
        return {k: _toml_safe(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_toml_safe(v) for v in value if v is not None]
    return value
