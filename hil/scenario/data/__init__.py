"""The shipped scenario files (``*.toml``); see docs/scenarios.md."""
