"""Generators by name: each entry makes instructions from scenes and says its version."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from vgpi.errors import UnknownNameError, VgpiError
from vgpi.generators.preprocess import SceneInput
from vgpi.model import InstructionTable


@dataclass(frozen=True)
class Generator:
    """A named instruction generator and its version (written into every row it makes)."""

    name: str
    version: str
    generate: Callable[[Sequence[SceneInput]], InstructionTable]


_REGISTRY: dict[str, Generator] = {}


def register(generator: Generator) -> Generator:
    """Add a generator; a second one under the same name is an error."""
    if generator.name in _REGISTRY:
        raise VgpiError(f"a generator named {generator.name!r} is already registered")
    _REGISTRY[generator.name] = generator
    return generator


def get_generator(name: str) -> Generator:
    """The generator called `name`; an unknown name gets the close and the known names."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise UnknownNameError("generator", name, _REGISTRY) from None


def generator_names() -> list[str]:
    return sorted(_REGISTRY)


def _builtins() -> None:
    from vgpi.generators import gvcci, pseudoq

    register(Generator("gvcci", gvcci.VERSION, lambda scenes: gvcci.generate(scenes)))
    register(Generator("pseudoq", pseudoq.VERSION, lambda scenes: pseudoq.generate(scenes)))


_builtins()
