"""Scenarios: the seed systems as TOML files, built into an emulated machine and a host, run and reported.

- :mod:`hil.scenario.schema`: the file format, validated (:func:`load_scenario`, :func:`list_scenarios`);
- :mod:`hil.scenario.build`: the machine (drives, true plant, co-simulation) and the host (model, law,
  trajectory) of a scenario;
- :mod:`hil.scenario.run`: a lockstep run with its checks (:func:`run_lockstep`);
- :mod:`hil.scenario.report`: the report folder (plots, time series, CAN trace, summary).

Format and shipped scenarios: ``docs/scenarios.md``.
"""

from .schema import Scenario, ScenarioError, apply_override, list_scenarios, load_scenario, parse_scenario, scenario_path

__all__ = [
    "Scenario",
    "ScenarioError",
    "apply_override",
    "list_scenarios",
    "load_scenario",
    "parse_scenario",
    "scenario_path",
]
