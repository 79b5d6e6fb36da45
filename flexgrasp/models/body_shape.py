"""Body shapes in human units for anny: age (years), height (m), weight (kg) and a gender mix,
mapped to anny's phenotype sliders (0-1), and measured back from the mesh.

anny's sliders are MakeHuman's: ``age`` 0-1 is not years, ``height`` and ``weight`` are
relative to the age. The mapping uses what anny ships for it: its morphological age mapping
(slider <-> years, calibrated on WHO height-for-age data: ``anny/data/shape_calibration``), and
its own anthropometry (height = the rest mesh's extent along z, mass = its volume x 980
kg/m^3). Height and weight are found by bisection on their sliders, the other sliders held:
both grow monotonically with their slider. A target outside what anny can make at that age
(slider 0 or 1) is an error that names the reachable range.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch

from flexgrasp.errors import ConfigError

#: anny's slider values and the ages (years) they stand for (anny 0.6, shape_calibration):
#: linear between anchors
ANNY_AGE_ANCHORS = (0.0, 0.05, 0.215, 0.415, 0.67, 0.77, 0.83, 1.0)
AGE_YEARS_ANCHORS = (0.0, 1.0, 4.0, 11.0, 16.0, 18.0, 64.0, 110.0)
#: body density anny's anthropometry assumes (kg/m^3)
DENSITY_KG_M3 = 980.0


@dataclass(frozen=True)
class BodyMeasures:
    """What a phenotype gives: age (years), height (m, the rest mesh's extent along z) and
    mass (kg, its volume x :data:`DENSITY_KG_M3`)."""

    age_years: float
    height_m: float
    mass_kg: float


def _interp(x: float, xs: tuple[float, ...], ys: tuple[float, ...]) -> float:
    for i in range(len(xs) - 1):
        if x <= xs[i + 1] or i == len(xs) - 2:
            t = (x - xs[i]) / (xs[i + 1] - xs[i])
            return ys[i] + t * (ys[i + 1] - ys[i])
    raise AssertionError("unreachable")


def age_slider(age_years: float) -> float:
    """anny's ``age`` slider for an age in years."""
    return min(max(_interp(age_years, AGE_YEARS_ANCHORS, ANNY_AGE_ANCHORS), 0.0), 1.0)


def age_years(slider: float) -> float:
    """The age in years anny's ``age`` slider stands for."""
    return _interp(slider, ANNY_AGE_ANCHORS, AGE_YEARS_ANCHORS)


@functools.lru_cache(maxsize=1)
def _anny():
    from flexgrasp.models.anny_model import _load_anny

    model = _load_anny("anny", "anny")  # the body model's own (cached: loaded once)
    faces = torch.as_tensor(model.get_triangular_faces()).long()
    return model, faces


def measure(phenotype: dict[str, float]) -> BodyMeasures:
    """The age, height and mass of anny at ``phenotype`` (sliders 0-1)."""
    model, faces = _anny()
    with torch.no_grad():
        v = model(phenotype_kwargs={k: float(x) for k, x in phenotype.items()})["rest_vertices"]
        v = v[0].double()
    tri = v[faces]
    volume = float(torch.linalg.det(tri).sum().abs() / 6.0)
    return BodyMeasures(
        age_years=age_years(float(phenotype.get("age", 0.5))),
        height_m=float(v[:, 2].max() - v[:, 2].min()),
        mass_kg=volume * DENSITY_KG_M3,
    )


def _solve(phenotype: dict, key: str, target: float, read, what: str, unit: str) -> dict:
    """``phenotype`` with slider ``key`` set so that ``read(measure(...))`` is ``target``."""
    lo, hi = dict(phenotype, **{key: 0.0}), dict(phenotype, **{key: 1.0})
    low, high = read(measure(lo)), read(measure(hi))
    if not low <= target <= high:
        age = age_years(float(phenotype.get("age", 0.5)))
        raise ConfigError(
            f"body {what} {target:g} {unit} is outside what anny makes at {age:.0f} years "
            f"(and the other settings): {low:.2f}-{high:.2f} {unit}"
        )
    a, b = 0.0, 1.0
    for _ in range(24):  # 6e-8 of the slider: far below a millimetre or a gram
        mid = 0.5 * (a + b)
        if read(measure(dict(phenotype, **{key: mid}))) < target:
            a = mid
        else:
            b = mid
    return dict(phenotype, **{key: 0.5 * (a + b)})


def anny_phenotype(
    base: dict[str, float],
    age: float | None = None,
    height_m: float | None = None,
    weight_kg: float | None = None,
    gender: float | None = None,
) -> dict[str, float]:
    """anny's sliders for a body given in human units (None: ``base``'s value): age in years,
    height in metres, weight in kg, gender 0 (male) - 1 (female). Height is matched first,
    then weight at that height, then height once more (weight moves it a little)."""
    p = dict(base)
    if gender is not None:
        p["gender"] = float(gender)
    if age is not None:
        p["age"] = age_slider(float(age))
    if height_m is not None:
        p = _solve(p, "height", height_m, lambda m: m.height_m, "height", "m")
    if weight_kg is not None:
        p = _solve(p, "weight", weight_kg, lambda m: m.mass_kg, "weight", "kg")
        if height_m is not None:  # weight changes the height a little: match it again
            p = _solve(p, "height", height_m, lambda m: m.height_m, "height", "m")
    return p


#: the ages (years) a population is drawn from, uniformly: people who stand and reach
POPULATION_AGES = (5.0, 80.0)


def sample_population(count: int, seed: int = 0) -> list[dict[str, float]]:
    """``count`` anny phenotypes drawn from anny's own shape distribution
    (``anny.shape_distribution.SimpleShapeDistribution``: height, weight, muscle and
    proportions given the age from WHO-calibrated Beta distributions, per sex), with the age
    uniform over :data:`POPULATION_AGES` years and the gender mix uniform over 0-1; seeded."""
    from anny.shape_distribution import SimpleShapeDistribution

    model, _ = _anny()
    ages = torch.distributions.Uniform(
        torch.tensor(POPULATION_AGES[0], dtype=model.dtype),
        torch.tensor(POPULATION_AGES[1], dtype=model.dtype),
    )
    dist = SimpleShapeDistribution(model, morphological_age_distribution=ages)
    state = torch.random.get_rng_state()
    torch.manual_seed(seed)  # the distribution draws from the global generator
    try:
        _, drawn = dist.sample(count)
    finally:
        torch.random.set_rng_state(state)
    # the sliders the distribution models; any other is drawn uniformly there: left out
    keys = ("gender", "age", "muscle", "weight", "height", "proportions")
    return [{k: float(min(max(float(drawn[k][i]), 0.0), 1.0)) for k in keys} for i in range(count)]


__all__ = [
    "POPULATION_AGES",
    "sample_population",
    "BodyMeasures",
    "age_slider",
    "age_years",
    "anny_phenotype",
    "measure",
]
