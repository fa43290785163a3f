"""The version of twolink: the one place it is written (pyproject.toml reads it from here).

A module of its own, importing nothing, so that every layer may import it; the package face
(`twolink/__init__.py`) re-exports it as ``twolink.__version__``.
"""

__version__ = "0.1.0"
