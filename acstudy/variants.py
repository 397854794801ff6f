"""The variant axis of a study: declared variants and sampled ones.

A variant is one plant a study's runs are simulated on: plant-parameter values (the plant's
``signals.parameters``, sharing the nominal plant's compiled code), plant params (any key of
``[plant.params]``, e.g. a structural option: the variant builds its own plant), constant
disturbance levels that replace the scenarios' own
(ambient and air-side conditions), measurement noise and initial targets, and an additive bias
per sensed output. ``nominal`` (nothing changed) always exists. ``[uncertainty]`` draws
``samples`` variants named ``mc000``, ``mc001``, ... from declared distributions by a seeded
Latin hypercube or scrambled Sobol sequence (scipy.stats.qmc), each coordinate mapped through the
inverse CDF of its distribution truncated to its bounds: the same declaration gives the same
values on any machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from acstudy.params import Name
from acstudy.plantsignals import PlantSignals

NOMINAL = "nominal"
UNCERTAINTY = "uncertainty"  # names every sampled variant in ``run.variants``
SAMPLE_PREFIX = "mc"
MAX_SAMPLES = 100_000


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class VariantNoiseDecl(_Strict):
    std: Annotated[float, Field(ge=0)]


class VariantDecl(_Strict):
    """``[variants.NAME]``: what this variant changes; everything else is nominal."""

    description: str = ""
    plant: dict[Name, float] = Field(
        default_factory=dict, description="Declared plant parameter -> value (its unit; see "
                                          "`acstudy params PLANT`).")
    plant_params: dict[Name, Any] = Field(
        default_factory=dict, description="Plant params (keys of [plant.params], see `acstudy "
                                          "params PLANT`) over the study's: a table merges "
                                          "key by key, any other value replaces. The variant "
                                          "builds its own plant (its own compiled code if "
                                          "they change it); its signals must be the nominal "
                                          "plant's.")
    disturbances: dict[Name, float] = Field(
        default_factory=dict, description="Disturbance -> constant level replacing the "
                                          "scenario's signal for it (ambient, air flows).")
    bias: dict[Name, float] = Field(
        default_factory=dict, description="Sensed output -> additive sensor bias (its unit).")
    noise: dict[Name, VariantNoiseDecl] = Field(
        default_factory=dict, description="Output -> measurement noise, overriding the "
                                          "scenario's.")
    initial: dict[Name, float] | None = Field(
        None, description="Trim targets of the initial point, overriding the scenario's.")


class DistributionDecl(_Strict):
    """One uncertain quantity. uniform: on [low, high]; normal: mean (default nominal) and std;
    lognormal: median (default nominal) and sigma, the standard deviation of its logarithm;
    normal and lognormal are truncated to [low, high]. relative: low, high, mean, median and std
    are factors of the nominal value (not for a bias, whose nominal is 0)."""

    kind: Literal["uniform", "normal", "lognormal"]
    low: float = Field(description="Lower bound (distribution's unit, or a factor).")
    high: float = Field(description="Upper bound.")
    mean: float | None = None
    median: float | None = None
    std: float | None = Field(None, gt=0)
    sigma: float | None = Field(None, gt=0)
    relative: bool = False

    @model_validator(mode="after")
    def _shape(self):
        needs = {"uniform": (), "normal": ("std",), "lognormal": ("sigma",)}[self.kind]
        allowed = {"uniform": set(), "normal": {"mean", "std"},
                   "lognormal": {"median", "sigma"}}[self.kind]
        for name in needs:
            if getattr(self, name) is None:
                raise ValueError(f"a {self.kind} distribution needs {name}")
        extra = [n for n in ("mean", "median", "std", "sigma")
                 if getattr(self, n) is not None and n not in allowed]
        if extra:
            raise ValueError(f"a {self.kind} distribution takes no {', '.join(extra)}")
        if not self.low < self.high:
            raise ValueError(f"bounds are inverted or empty: low {self.low:g} >= high "
                             f"{self.high:g}")
        return self


class UncertaintyDecl(_Strict):
    """``[uncertainty]``: sampled variants mc000 ... over the declared distributions."""

    samples: int = Field(ge=1, le=MAX_SAMPLES, description="Number of sampled variants.")
    method: Literal["lhs", "sobol"] = Field("lhs", description="Latin hypercube or scrambled "
                                                               "Sobol sequence.")
    seed: Annotated[int, Field(ge=0, lt=2**32)] | None = Field(
        None, description="Seed of the sequence (default: the study seed).")
    plant: dict[Name, DistributionDecl] = Field(default_factory=dict)
    disturbances: dict[Name, DistributionDecl] = Field(default_factory=dict)
    bias: dict[Name, DistributionDecl] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _something(self):
        if not (self.plant or self.disturbances or self.bias):
            raise ValueError("declares no distribution (plant, disturbances or bias)")
        return self


@dataclass(frozen=True)
class Variant:
    """One resolved variant: ``kind`` "nominal", "declared" or "sampled"."""

    name: str
    kind: str
    plant: dict[str, float] = field(default_factory=dict)
    disturbances: dict[str, float] = field(default_factory=dict)
    bias: dict[str, float] = field(default_factory=dict)
    noise: dict[str, float] = field(default_factory=dict)
    initial: dict[str, float] | None = None
    plant_params: dict[str, Any] = field(default_factory=dict)

    def record(self) -> dict[str, Any]:
        """The variant as the manifest stores it."""
        data = {"kind": self.kind, "plant": self.plant, "disturbances": self.disturbances,
                "bias": self.bias}
        if self.plant_params:
            data["plant_params"] = self.plant_params
        if self.noise:
            data["noise"] = self.noise
        if self.initial is not None:
            data["initial"] = self.initial
        return data


def sample_names(count: int) -> list[str]:
    width = max(3, len(str(count - 1)))
    return [f"{SAMPLE_PREFIX}{i:0{width}d}" for i in range(count)]


GROUPS = ("plant", "disturbances", "bias")


def nominal_values(signals: PlantSignals) -> dict[str, dict[str, float]]:
    """Per group, every name a variant may set with its nominal value (bias: 0 per sensor)."""
    sensed = [s.output for s in signals.sensors] or list(signals.names("outputs"))
    return {"plant": {p.name: p.nominal for p in signals.parameters},
            "disturbances": {s.name: s.nominal for s in signals.disturbances},
            "bias": dict.fromkeys(sensed, 0.0)}


def absolute_bounds(decl: DistributionDecl, nominal: float) -> tuple[float, float]:
    scale = nominal if decl.relative else 1.0
    return sorted((decl.low * scale, decl.high * scale))  # type: ignore[return-value]


def check_variants(variants: dict[str, VariantDecl], uncertainty: UncertaintyDecl | None,
                   signals: PlantSignals, errors: list[tuple[str, str]]) -> None:
    """Every name a variant or distribution uses is declared by the plant, values are within the
    parameters' bounds, and each distribution's bounds hold its nominal value."""
    known = nominal_values(signals)
    bounds = {p.name: (p.lower, p.upper, p.unit) for p in signals.parameters}

    def check_name(group: str, name: str, key: str) -> bool:
        if name in known[group]:
            return True
        what = {"plant": "declares no parameter", "disturbances": "has no disturbance",
                "bias": "has no sensed output"}[group]
        choices = ", ".join(known[group]) or "none"
        errors.append((key, f"the plant {what} {name!r} (it has: {choices})"))
        return False

    def check_bounds(name: str, value: float, key: str) -> None:
        lower, upper, unit = bounds[name]
        if not lower <= value <= upper:
            errors.append((key, f"{value:g} {unit} is outside the parameter's range "
                                f"{lower:g} to {upper:g} {unit}"))

    outputs, inputs = signals.names("outputs"), signals.names("inputs")
    for variant, decl in variants.items():
        for group in GROUPS:
            for name, value in getattr(decl, group).items():
                key = f"variants.{variant}.{group}.{name}"
                if check_name(group, name, key) and group == "plant":
                    check_bounds(name, value, key)
        for group, allowed in (("noise", outputs), ("initial", outputs + inputs)):
            for name in getattr(decl, group) or {}:
                if name not in allowed:
                    errors.append((f"variants.{variant}.{group}.{name}",
                                   f"the plant has no signal {name!r} for {group} (it has: "
                                   f"{', '.join(allowed)})"))
    if uncertainty is None:
        return
    for group in GROUPS:
        for name, dist in getattr(uncertainty, group).items():
            key = f"uncertainty.{group}.{name}"
            if not check_name(group, name, key):
                continue
            nominal = known[group][name]
            if dist.relative and group == "bias":
                errors.append((key, "a bias has nominal 0: give absolute bounds "
                                    "(relative = false)"))
                continue
            low, high = absolute_bounds(dist, nominal)
            if not low <= nominal <= high:
                errors.append((key, f"bounds {low:g} to {high:g} exclude the nominal value "
                                    f"{nominal:g}"))
            if group == "plant":
                for value, end in ((low, "low"), (high, "high")):
                    check_bounds(name, value, f"{key}.{end}")


def _inverse_cdf(decl: DistributionDecl, nominal: float, u: np.ndarray) -> np.ndarray:
    """Values of the distribution (truncated to its bounds) at probabilities ``u``."""
    from scipy import stats
    scale = nominal if decl.relative else 1.0
    low, high = absolute_bounds(decl, nominal)
    if decl.kind == "uniform":
        return low + u * (high - low)
    if decl.kind == "normal":
        mean = nominal if decl.mean is None else decl.mean * scale
        std = decl.std * abs(scale)
        dist = stats.truncnorm((low - mean) / std, (high - mean) / std, loc=mean, scale=std)
        return dist.ppf(u)
    median = nominal if decl.median is None else decl.median * scale
    if not (low > 0 and median > 0):
        raise ValueError("a lognormal distribution needs a positive median and low bound")
    mu, sigma = math.log(median), decl.sigma
    dist = stats.truncnorm((math.log(low) - mu) / sigma, (math.log(high) - mu) / sigma,
                           loc=mu, scale=sigma)
    return np.exp(dist.ppf(u))


def sample_variants(uncertainty: UncertaintyDecl, signals: PlantSignals,
                    study_seed: int) -> list[Variant]:
    """The sampled variants: coordinates in the declaration's order (plant, disturbances,
    bias; names in file order), one row of the sequence per variant."""
    from scipy.stats import qmc
    known = nominal_values(signals)
    columns = [(group, name, dist) for group in GROUPS
               for name, dist in getattr(uncertainty, group).items()]
    seed = study_seed if uncertainty.seed is None else uncertainty.seed
    if uncertainty.method == "lhs":
        engine = qmc.LatinHypercube(d=len(columns), seed=np.random.default_rng(seed))
    else:
        engine = qmc.Sobol(d=len(columns), scramble=True, seed=np.random.default_rng(seed))
    u = engine.random(uncertainty.samples)
    values = [_inverse_cdf(dist, known[group][name], u[:, j])
              for j, (group, name, dist) in enumerate(columns)]
    variants = []
    for i, name in enumerate(sample_names(uncertainty.samples)):
        groups: dict[str, dict[str, float]] = {g: {} for g in GROUPS}
        for j, (group, quantity, _) in enumerate(columns):
            groups[group][quantity] = float(values[j][i])
        variants.append(Variant(name, "sampled", **groups))
    return variants


def declared_variants(variants: dict[str, VariantDecl]) -> list[Variant]:
    return [Variant(name, "declared", dict(d.plant), dict(d.disturbances), dict(d.bias),
                    {k: n.std for k, n in d.noise.items()},
                    None if d.initial is None else dict(d.initial), dict(d.plant_params))
            for name, d in variants.items()]


def merged_params(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``override``'s values: tables in both merge key by key (recursively),
    any other value replaces."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged_params(out[key], value)
        else:
            out[key] = value
    return out


def check_variant_names(variants: dict[str, VariantDecl], uncertainty: UncertaintyDecl | None,
                        chosen: list[str] | None, errors: list[tuple[str, str]]) -> None:
    """Declared names must not collide with nominal or sample names; ``run.variants`` names
    declared ones, ``nominal`` or ``uncertainty``."""
    samples = set(sample_names(uncertainty.samples)) if uncertainty else set()
    for name in variants:
        if name in (NOMINAL, UNCERTAINTY) or name in samples:
            errors.append((f"variants.{name}", f"{name!r} is reserved ({NOMINAL}, "
                           f"{UNCERTAINTY} and the sample names {SAMPLE_PREFIX}NNN)"))
    allowed = [NOMINAL, *variants] + ([UNCERTAINTY] if uncertainty else [])
    for i, name in enumerate(chosen or []):
        if name not in allowed:
            errors.append((f"run.variants.{i}", f"{name!r} is not a variant (declared: "
                           f"{', '.join(allowed)})"))
        elif name in chosen[:i]:
            errors.append((f"run.variants.{i}", f"{name!r} is listed twice"))


def study_variants(variants: dict[str, VariantDecl], uncertainty: UncertaintyDecl | None,
                   chosen: list[str] | None, signals: PlantSignals | None,
                   study_seed: int) -> list[Variant]:
    """The variants a study runs, in ``run.variants`` order (default: nominal, the declared
    ones, then the samples). ``signals`` (the plant's) is needed only to sample."""
    order = chosen or [NOMINAL, *variants] + ([UNCERTAINTY] if uncertainty else [])
    declared = {v.name: v for v in declared_variants(variants)}
    result: list[Variant] = []
    for name in order:
        if name == NOMINAL:
            result.append(Variant(NOMINAL, "nominal"))
        elif name == UNCERTAINTY:
            result.extend(sample_variants(uncertainty, signals, study_seed))
        else:
            result.append(declared[name])
    return result
