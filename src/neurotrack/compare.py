"""Run one scenario under several controllers, estimators and/or plants and tabulate the
results.

Every variant keeps the scenario's seed, so all of them draw the same random numbers from
the same streams (``neurotrack.sensors``): the noise realisations are identical and the
differences in the table are the controller's, estimator's or plant's alone.
:func:`neurotrack.io.compare.write_comparison` writes a comparison's directory.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

from neurotrack.batch import loop_features
from neurotrack.params import CONTROLLER, ESTIMATOR, PLANT
from neurotrack.result import Result
from neurotrack.scenario import Scenario, ScenarioError, validate_scenario
from neurotrack.simulate import simulate

CONTROLLERS = CONTROLLER.names
ESTIMATORS = ESTIMATOR.names
PLANTS = PLANT.names

TABLE_METRICS = (
    "velocity_jump",
    "angular_velocity_jump",
    "peak_v_cmd",
    "peak_torque",
    "position_rmse",
    "heading_rmse",
    "pose_estimate_rmse",
    "final_position_error",
    "settling_time",
    "control_effort",
)
"""The metrics of the comparison table, in column order."""


@dataclass(frozen=True)
class Comparison:
    """The runs of a comparison.

    Attributes
    ----------
    results : dict of str to Result
        One run per variant, keyed by its label (``"bioinspired"``, ``"ukf"``, or
        ``"bioinspired/ukf"`` when both axes vary), in the order asked for.
    """

    results: dict[str, Result]

    def table(self) -> list[dict[str, str | float | None]]:
        """One row per variant: ``label`` and the :data:`TABLE_METRICS`."""
        rows = []
        for label, result in self.results.items():
            metrics = result.metrics()
            rows.append({"label": label, **{name: metrics[name] for name in TABLE_METRICS}})
        return rows

    def to_pandas(self):
        """The table as a ``pandas.DataFrame`` indexed by label (needs pandas)."""
        # pandas is an optional extra, loaded only when asked for.
        import pandas as pd

        return pd.DataFrame(self.table()).set_index("label")


def _names(values: Sequence[str] | None, allowed: Sequence[str], key: str) -> list[str | None]:
    """The names of one axis, checked: ``[None]`` for an axis not given."""
    if values is None:
        return [None]
    # A bare string is a sequence of one-letter names; say what was meant instead.
    if isinstance(values, (str, bytes)):
        raise ScenarioError(
            f"{key}: expected a list of names, e.g. {key}=[{values!r}], not the string "
            f"{values!r}; allowed: {', '.join(allowed)}"
        )
    if not isinstance(values, Sequence) or not all(isinstance(v, str) for v in values):
        raise ScenarioError(
            f"{key}: expected a list of names (str), got {values!r}; allowed: {', '.join(allowed)}"
        )
    values = [v.strip() for v in values]
    if not values or any(not v for v in values):
        raise ScenarioError(f"{key}: expected a comma-separated list of {', '.join(allowed)}")
    unknown = [v for v in values if v not in allowed]
    if unknown:
        raise ScenarioError(
            f"{key}: unknown {', '.join(map(repr, unknown))}; allowed: {', '.join(allowed)}"
        )
    if len(set(values)) != len(values):
        raise ScenarioError(f"{key}: each name may appear once (got {', '.join(values)})")
    return list(values)


def variants(
    scenario: Scenario,
    controllers: Sequence[str] | None = None,
    estimators: Sequence[str] | None = None,
    plants: Sequence[str] | None = None,
) -> dict[str, Scenario]:
    """The validated scenarios of a comparison, keyed by label.

    Parameters
    ----------
    scenario : Scenario
        The base scenario (its seed is kept by every variant).
    controllers, estimators, plants : sequence of str, optional
        ``controller.kind``, ``estimator.kind`` and ``plant.kind`` values; at least one
        axis.  Several axes give every combination, labelled ``controller/estimator/plant``
        (the axes given only).

    Raises
    ------
    ScenarioError
        Unknown names, an empty list, a bare string or anything else than a sequence of
        strings, neither axis given, or a variant that is not a valid scenario (e.g. the
        oracle-only kinematic mode with a UKF).
    """
    if controllers is None and estimators is None and plants is None:
        raise ScenarioError(
            "compare: give --controllers, --estimators and/or --plants, e.g. "
            "--controllers bioinspired,conventional"
        )
    axes = [
        ("controller", _names(controllers, CONTROLLERS, "controllers")),
        ("estimator", _names(estimators, ESTIMATORS, "estimators")),
        ("plant", _names(plants, PLANTS, "plants")),
    ]
    base = scenario.model_dump()
    out = {}
    for combo in itertools.product(*(names for _, names in axes)):
        data = {**base, **{section: dict(base[section]) for section, _ in axes}}
        for (section, _), kind in zip(axes, combo, strict=False):
            if kind is not None:
                data[section]["kind"] = kind
        label = "/".join(x for x in combo if x is not None)
        out[label] = validate_scenario(data, f"compare variant {label!r}")
    return out


def compare(
    scenario: Scenario,
    controllers: Sequence[str] | None = None,
    estimators: Sequence[str] | None = None,
    on_run=None,
    plants: Sequence[str] | None = None,
) -> Comparison:
    """Run a scenario once per controller, estimator and/or plant, with the same noise.

    Parameters
    ----------
    scenario : Scenario
    controllers, estimators, plants : sequence of str, optional
        See :func:`variants`; several axes given means every combination.
    on_run : callable, optional
        Called with the label after each run (for progress displays).

    Returns
    -------
    Comparison

    Raises
    ------
    ScenarioError
        As :func:`variants`.
    """
    results = {}
    runs = variants(scenario, controllers, estimators, plants)
    # One compiled loop for all the variants, whatever features each turns on.
    features = loop_features(runs.values())
    for label, variant in runs.items():
        results[label] = simulate(variant, features=features)
        if on_run is not None:
            on_run(label)
    return Comparison(results)
