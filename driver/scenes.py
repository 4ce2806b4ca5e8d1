"""The scene a command runs: a scene argument as a file (`resolve_scene`), its load with every check a coupled run
makes (`load_scene`: the engine's, then the hydraulic cylinder's of the scene's hydraulic start values, so that
every command refuses a scene the coupled run would refuse, naming the key) and whether it runs coupled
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


def load_scene(source):
    """The scene of a TOML file path or a parsed dict (`flexmbs.scene.load_scene`), its hydraulic parameter tables
    checked; a SceneError names the key, e.g. ``cosimulation.hydraulics.bore: must be > 0, got -0.05``."""
    from flexmbs.scene import load_scene as load_mechanism_scene
    from flexmbs.scene_schema import SceneError
    from hydraulics.circuit import ParameterError, check_parameters      # loads CoolProp's fluids: only here
    scene = load_mechanism_scene(source)
    for path, values in scene.hydraulic_tables():
        try:
            check_parameters(values)
        except ParameterError as exc:
            raise SceneError(f"{path}.{exc}") from None
    return scene
