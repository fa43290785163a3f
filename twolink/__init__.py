"""twolink: hybrid simulation and control of the two-link hopping robot.

Reproduces and extends *Control of a Two-Link Robot to Achieve Sliding and
Hopping Gaits*. Units are SI throughout (m, kg, s, rad, N, N·m).

The Python API (`twolink.api`, loaded on first use so that ``import twolink`` stays light):

- `load_spec` - the validated spec from a file, a mapping or YAML text;
- `run` - run a spec, optionally writing its run directory, and get a `Result`;
- `open_run` - a saved run directory back as a `Result`;
- `Result` - outcome, metrics, summary, events, trajectory (pyarrow; ``to_pandas()``),
  figures (matplotlib) and ``log_to_rerun(recording)``;
- `SpecError`, `RunDirError` - what a bad spec or a damaged run directory raises.

Examples
--------
>>> import twolink
>>> result = twolink.run("experiments/hop.yaml")         # the paper's hop; nothing is written
>>> result.outcome, result.metrics["n"], round(result.metrics["advance"], 2)
('hopped', 1, 0.33)
>>> df = result.to_pandas()                              # needs pandas
>>> ax = df.plot(x="t", y="theta1")                      # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

from ._version import __version__

__all__ = ["load_spec", "run", "open_run", "Result", "SpecError", "RunDirError", "__version__"]

_API = frozenset(__all__) - {"__version__"}


def __getattr__(name: str) -> Any:
    """The API's names, imported from `twolink.api` on first access."""
    if name in _API:
        from . import api

        value = getattr(api, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'twolink' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _API)
