"""neurotrack: trajectory-tracking control and state estimation for differential-drive robots.

The public names, listed once here::

    from neurotrack import load_scenario, simulate
    scenario = load_scenario("report", overrides={"sim.duration": 5.0})
    result = simulate(scenario)
    result.metrics(), result.to_pandas()
    comparison = compare(scenario, controllers=["bioinspired", "conventional"])
    from neurotrack import plots; plots.figure_path(result)

The package root is a lazy facade over the layers (PEP 562): a name is imported from the module
that owns it the first time it is used, so ``import neurotrack`` alone, or the command line's
``list``, ``show`` and ``validate``, load no numba kernels.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from typing import Any

__version__ = "0.1.0"

# Each public name -> the module that owns it.
_HOMES: dict[str, str] = {
    "COLUMNS": "neurotrack.layout",
    "Comparison": "neurotrack.compare",
    "PlantWarning": "neurotrack.scenario",
    "Result": "neurotrack.result",
    "Scenario": "neurotrack.scenario",
    "ScenarioError": "neurotrack.scenario",
    "SimulationError": "neurotrack.simulate",
    "StabilityWarning": "neurotrack.scenario",
    "Tracker": "neurotrack.tracker",
    "compare": "neurotrack.compare",
    "load_run": "neurotrack.io.runs",
    "load_scenario": "neurotrack.scenario",
    "preset_names": "neurotrack.scenario",
    "scenario_to_toml": "neurotrack.scenario",
    "simulate": "neurotrack.simulate",
    "write_run": "neurotrack.io.runs",
}

__all__ = [
    "COLUMNS",
    "Comparison",
    "PlantWarning",
    "Result",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "StabilityWarning",
    "Tracker",
    "compare",
    "load_run",
    "load_scenario",
    "preset_names",
    "scenario_to_toml",
    "simulate",
    "write_run",
]

# The functions named like the module that owns them (neurotrack.simulate.simulate,
# neurotrack.compare.compare).
_SHADOWED = frozenset(name for name, home in _HOMES.items() if home == f"{__name__}.{name}")


def __getattr__(name: str) -> Any:
    """Import a public name from its module on first use; a submodule on first access."""
    home = _HOMES.get(name)
    if home is not None:
        value = getattr(importlib.import_module(home), name)
        globals()[name] = value
        return value
    # `import neurotrack; neurotrack.plots.figure_path(...)`, as when the root imported all.
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """The package's module type: a submodule does not hide the function named like it.

    Importing a submodule binds it as an attribute of its package, so once anything imported
    ``neurotrack.simulate`` (the module), ``neurotrack.simulate`` would no longer reach
    ``__getattr__`` and the function. The function is bound instead, as the eager package
    root did; the module stays in ``sys.modules`` for ``from neurotrack.simulate import ...``.
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _SHADOWED and isinstance(value, types.ModuleType):
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
