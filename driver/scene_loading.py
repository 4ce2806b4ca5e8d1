"""The driver's scene load: the engine's checks (`flexmbs.scene.load_scene`) and the hydraulic cylinder's check
of the scene's hydraulic start values (`hydraulics.circuit.check_parameters`), so that every command refuses a
scene the coupled run would refuse when it loads it, naming the key."""
from flexmbs.scene import load_scene as load_mechanism_scene
from flexmbs.scene_schema import SceneError


def load_scene(source):
    """The scene of a TOML file path or a parsed dict (`flexmbs.scene.load_scene`), its hydraulic parameter tables
    checked; a SceneError names the key, e.g. ``cosimulation.hydraulics.bore: must be > 0, got -0.05``."""
    from hydraulics.circuit import ParameterError, check_parameters      # loads CoolProp's fluids: only here
    scene = load_mechanism_scene(source)
    for path, values in scene.hydraulic_tables():
        try:
            check_parameters(values)
        except ParameterError as exc:
            raise SceneError(f"{path}.{exc}") from None
    return scene
