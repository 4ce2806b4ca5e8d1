"""The scene a command runs: a scene argument as a file (`resolve_scene`) and whether the scene runs coupled
(`has_cosimulation_input`)."""
from pathlib import Path

from driver.build_fmus import shipped


def resolve_scene(scene):
    """A scene file path, or the name of a scene shipped with the package (models/)."""
    path = Path(scene)
    if path.is_file():
        return path
    models = shipped('models')
    if (models / f'{scene}.toml').is_file():
        return models / f'{scene}.toml'
    names = sorted(p.stem for p in models.glob('*.toml'))
    raise SystemExit(f"error: scene {scene!r} is neither a file nor a shipped scene (shipped: {', '.join(names)})")


def has_cosimulation_input(scene):
    """The scene has an actuator driven by a co-simulation master (`input = true`)."""
    return any(f.kind == 'actuator' and getattr(f, 'is_input', False) for f in scene.forces)
