"""Generators by name: each entry makes instructions from scenes and says its version."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from vgpi.errors import UnknownNameError, VgpiError
from vgpi.generators.preprocess import SceneInput
from vgpi.model import InstructionTable


@dataclass(frozen=True)
class Generator:
    """A named instruction generator and its version (written into every row it makes).

    `generate(scenes, **options)`; `in_build`: whether `vgpi build` runs it for the train configs
    (the official reference modes need files vgpi does not ship)."""

    name: str
    version: str
    generate: Callable[..., InstructionTable]
    in_build: bool = True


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


def generator_names(in_build: bool = False) -> list[str]:
    """Every registered name (only those `vgpi build` runs, with `in_build`)."""
    return sorted(n for n, g in _REGISTRY.items() if g.in_build or not in_build)


def _gvcci(
    scenes: Sequence[SceneInput], drop_ambiguous: bool = False, **_: object
) -> InstructionTable:
    from dataclasses import replace

    from vgpi.generators import gvcci

    return gvcci.generate(scenes, replace(gvcci.GvcciConfig(), drop_ambiguous=drop_ambiguous))


def _pseudoq(
    scenes: Sequence[SceneInput], drop_ambiguous: bool = False, **_: object
) -> InstructionTable:
    from dataclasses import replace

    from vgpi.generators import pseudoq

    return pseudoq.generate(scenes, replace(pseudoq.PseudoqConfig(), drop_ambiguous=drop_ambiguous))


def _gvcci_plus(
    scenes: Sequence[SceneInput], drop_ambiguous: bool = False, **_: object
) -> InstructionTable:
    from dataclasses import replace

    from vgpi.generators import gvcci, gvcci_plus

    base = replace(gvcci.GvcciConfig(), drop_ambiguous=drop_ambiguous)
    return gvcci_plus.generate(scenes, gvcci_plus.GvcciPlusConfig(base=base))


def _gvcci_official(
    scenes: Sequence[SceneInput],
    class_list: str | None = None,
    sample_per_image: int | None = None,
    **_: object,
) -> InstructionTable:
    from vgpi.generators import official

    if class_list is None:
        raise VgpiError(
            "gvcci-official needs --class-list non_filtering_classes.txt (the official "
            "repository's instruction_generation/data/statistic/non_filtering_classes.txt)"
        )
    classes = official.read_official_class_list(class_list)
    return official.generate(
        scenes, official.OfficialConfig(classes=classes, sample_per_image=sample_per_image)
    )


def _pseudoq_official(
    scenes: Sequence[SceneInput],
    class_dir: str | None = None,
    sample_per_image: int | None = None,
    **_: object,
) -> InstructionTable:
    from vgpi.generators import pseudoq_official as po

    if class_dir is None:
        raise VgpiError(
            "pseudoq-official needs --class-dir: Pseudo-Q's data/statistic folder "
            "(detect_people_classes.txt, detect_hat_classes.txt, ...)"
        )
    people, clothes = po.read_class_dir(class_dir)
    config = po.PseudoqOfficialConfig(
        people=people, clothes=clothes, sample_per_image=sample_per_image
    )
    return po.generate(scenes, config)


def _builtins() -> None:
    from vgpi.generators import gvcci, gvcci_plus, official, pseudoq, pseudoq_official

    register(Generator("gvcci", gvcci.VERSION, _gvcci))
    register(Generator("pseudoq", pseudoq.VERSION, _pseudoq))
    # beyond the paper, opt-in: not in `vgpi build`; the lifelong loop generates it at arrival
    register(Generator("gvcci+", gvcci_plus.VERSION, _gvcci_plus, in_build=False))
    register(Generator("gvcci-official", official.VERSION, _gvcci_official, in_build=False))
    register(
        Generator("pseudoq-official", pseudoq_official.VERSION, _pseudoq_official, in_build=False)
    )


_builtins()
