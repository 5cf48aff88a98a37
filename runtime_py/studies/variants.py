"""Perturbations of the plant: ``mc --vary KEY=SPREAD``.

KEY is a parameter path ``table.key`` of the controller's parameter file in
one of the tables the plant's generated code depends on (:data:`PLANT_TABLES`):
a number, or a list of numbers scaled as a whole by one factor (e.g.
``platform.inertia``: the same shape of body, heavier or lighter). Each run
draws, per KEY, u uniform in [-1, 1] and gives its plant the value
nominal * (1 + SPREAD u): uniform within +-SPREAD relative, standard deviation
SPREAD / sqrt(3). 0 < SPREAD < 1, so a positive parameter stays positive. The
controller keeps the nominal file (its model, gains and tuning); the sensor
noise is the nominal file's too.

:func:`plant_for` is the one place that turns a variant into a plant: today a
plant generated and compiled from the variant's parameter file (cached by its
hash, ``runtime_py.sim.plants``).
"""
from __future__ import annotations

import hashlib
import json
import threading
import warnings
from dataclasses import dataclass

import numpy as np

from modelgen import paths, plant as mp
from modelgen.params import ParameterError, Params, loads_params
from runtime_py.native.compiled import CompiledModel
from runtime_py.sim.plants import GeneratedPlant, ParametricPlant, ensure_generated, plant_name
from runtime_py.studies.tables import dump_toml

#: the tables whose values reach the plant's generated code (plant_step, measurement)
PLANT_TABLES = ("geometry", "platform", "legs", "environment", "actuators")
DISTRIBUTION = "uniform"


class VaryError(ValueError):
    """A bad ``--vary``: the message is one line naming the problem."""


@dataclass(frozen=True)
class Vary:
    """One perturbed parameter: ``key`` "table.key", ``spread`` the relative half-width."""

    key: str
    spread: float


def parse_vary(text: str) -> Vary:
    """``KEY=SPREAD`` as a :class:`Vary` (the key is checked by :func:`check_varies`)."""
    key, eq, value = (s.strip() for s in text.partition("="))
    if not eq or not key or not value:
        raise VaryError(f"--vary {text!r}: expected KEY=SPREAD, e.g. platform.mass=0.1")
    try:
        spread = float(value)
    except ValueError:
        raise VaryError(f"--vary {text}: the spread {value!r} is not a number") from None
    if not 0 < spread < 1:
        raise VaryError(f"--vary {text}: the spread is a relative half-width, 0 < SPREAD < 1 "
                        f"(0.1: +-10 %), not {value}")
    return Vary(key, spread)


def _numeric(v) -> bool:
    if isinstance(v, list):
        return len(v) > 0 and all(_numeric(x) for x in v)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _nominal(params: Params, key: str):
    """The value of ``table.key`` in the parameter file; VaryError if it is not
    a number (or list of numbers) of a plant table."""
    table, dot, name = key.partition(".")
    doc = params.raw
    if not dot or not table or not name or "." in name:
        raise VaryError(f"--vary {key}: a parameter is named table.key, e.g. platform.mass")
    if table not in PLANT_TABLES:
        raise VaryError(f"--vary {key}: [{table}] is not a table of the plant (the plant's code "
                        f"depends on {', '.join(PLANT_TABLES)}; the controller keeps the nominal "
                        "file)")
    section = doc.get(table)
    if not isinstance(section, dict) or name not in section:
        known = ", ".join(k for k, v in (section or {}).items() if _numeric(v))
        raise VaryError(f"--vary {key}: {params.source_name} has no {name} in [{table}]"
                        + (f" (numbers there: {known})" if known else ""))
    value = section[name]
    if not _numeric(value):
        raise VaryError(f"--vary {key}: {name} = {json.dumps(value)} is not a number")
    return value


def _scale(value, factor: float):
    if isinstance(value, list):
        return [_scale(v, factor) for v in value]
    return float(value) * factor


def variant_document(doc: dict, variant) -> dict:
    """A deep copy of the parameter document ``doc`` with the variant's
    ((table.key, value), ...) set."""
    out = json.loads(json.dumps(doc))
    for key, value in variant:
        table, _, name = key.partition(".")
        out[table][name] = value
    return out


def variant_params(params: Params, variant, label: str) -> Params:
    """The validated parameters of a variant (ParameterError as ``load_params``)."""

    text = dump_toml(variant_document(params.raw, variant))
    with warnings.catch_warnings():     # the nominal file's warnings were shown already
        warnings.simplefilter("ignore")
        return loads_params(text, source=label)


def check_varies(varies: list[Vary], params: Params) -> None:
    """Refuse repeated keys, keys not in the file, and spreads that make a
    parameter invalid at either end of its range (the other parameters nominal)."""
    seen = set()
    for v in varies:
        if v.key in seen:
            raise VaryError(f"--vary {v.key}: given twice")
        seen.add(v.key)
        nominal = _nominal(params, v.key)
        for sign in (-1, 1):
            factor = 1 + sign * v.spread
            try:
                variant_params(params, [(v.key, _scale(nominal, factor))], "the variant")
            except ParameterError as exc:
                raise VaryError(f"--vary {v.key}={v.spread:g}: at {factor:g} x nominal the "
                                f"parameters are invalid: {exc.problems[0]}") from None


def draw_variant(varies: list[Vary], params: Params, rng: np.random.Generator) -> tuple:
    """One run's plant values ((key, value), ...), in the order of ``varies``."""
    u = rng.uniform(-1.0, 1.0, size=len(varies))
    return tuple((v.key, _scale(_nominal(params, v.key), 1 + v.spread * float(ui)))
                 for v, ui in zip(varies, u))


def variant_hash(variant) -> str:
    """A short hash naming a variant (its keys and exact values)."""
    return hashlib.sha256(json.dumps(list(variant)).encode()).hexdigest()[:12]


# ---- the seam: a variant's plant ------------------------------------------------

_local = threading.local()      # compiled plants per thread: their buffers are not shared
PLANT_CACHE_SIZE = 4


def plant_for(variant, params: Params, xi0: np.ndarray, compiled=None):
    """The true plant of a run: None for the nominal one (the loop's default,
    the controller's own model), else the variant's platform starting at ``xi0``
    (12,): with ``compiled`` (the controller's CompiledModel) a
    ``plants.ParametricPlant`` (the physical parameters as an input: nothing
    generated or compiled; both loops run it) when the variant changes physical
    parameters only; else a ``plants.GeneratedPlant`` generated and compiled from
    the variant's parameter file (once per variant: the code is cached on disk
    by the file's hash, the loaded library per thread; the Python loop only).
    ParameterError for an invalid variant."""
    if not variant:
        return None

    tag = variant_hash(variant)
    plant_params = variant_params(params, variant, f"variant {tag}")
    if compiled is not None and not mp.parametric_problems(plant_params, params):
        return ParametricPlant(compiled, mp.plant_parameters(plant_params), xi0,
                               plant_name(f"variant {tag}", plant_params) + ", parametric",
                               params_sha256=plant_params.sha256)
    cache = getattr(_local, "plants", None)
    if cache is None:
        cache = _local.plants = {}
    if tag not in cache:
        if plant_params.sample_time != params.sample_time:
            raise ParameterError(f"variant {tag}", ["its sample time is not the controller's"])
        compiled = CompiledModel(ensure_generated(plant_params), paths.build_root() / "host")
        while len(cache) >= PLANT_CACHE_SIZE:
            cache.pop(next(iter(cache)))
        cache[tag] = (compiled, plant_name(f"variant {tag}", plant_params))
    compiled, name = cache[tag]
    return GeneratedPlant(compiled, xi0, name=name)


def describe(variant) -> str:
    """``key=value`` pairs of a variant, for messages."""
    def fmt(v):
        return f"{v:.6g}" if isinstance(v, float) else json.dumps(v)
    return ", ".join(f"{k}={fmt(v)}" for k, v in variant) if variant else "nominal"

