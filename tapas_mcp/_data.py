"""Where the product's data lives: ``resources/`` and ``skills/``, found with :mod:`importlib.resources`.

The repository keeps both directories at its top level. A wheel carries them inside the package
(``tapas_mcp/resources/<dir>`` and ``tapas_mcp/skills``, mapped at build time by pyproject.toml's
``force-include``); an editable install or a plain checkout finds them beside the package, so both
read the same files. Every data lookup of the product goes through this module (never through
``Path(__file__).parents[N]``). Paths are real files: the package must be installed unzipped,
which pip, pipx and uv always do.
"""

from __future__ import annotations

import functools
from importlib.resources import files
from pathlib import Path

__all__ = ["resources", "skills", "import_root", "checkout_root"]


@functools.cache
def _package_dir() -> Path:
    root = files(__package__ or "tapas_mcp")
    if not isinstance(root, Path):  # pragma: no cover - a zipped install
        raise RuntimeError(f"tapas_mcp must be installed as files, not zipped (found {root!r})")
    return root


def import_root() -> Path:
    """The directory holding the ``tapas_mcp`` package (what a child process needs on ``sys.path``)."""
    return _package_dir().parent


def checkout_root() -> Path | None:
    """The source checkout the package runs from (editable install or ``PYTHONPATH``), else None."""
    root = import_root()
    return root if (root / "pyproject.toml").is_file() and (root / "resources").is_dir() else None


@functools.cache
def _data_dir(name: str) -> Path:
    inside = _package_dir() / name  # a wheel: mapped into the package at build time
    if inside.is_dir():
        return inside
    checkout = checkout_root()
    return checkout / name if checkout is not None else inside


def resources(*parts: str) -> Path:
    """A path under ``resources/`` (prompts, examples, corpus, embeddings, demo, benchmarks)."""
    return _data_dir("resources").joinpath(*parts)


def skills(*parts: str) -> Path:
    """A path under ``skills/`` (the skill library definitions of each world)."""
    return _data_dir("skills").joinpath(*parts)
