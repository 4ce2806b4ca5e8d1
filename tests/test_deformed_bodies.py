"""The public state of the mechanism that the driver's plots read (`MechanismStepper.deformed_bodies`):
node positions and element stresses of every flexible body, nodal and Craig–Bampton reduced, against the
scene outputs' own implementations (`NodePosition` through the node's elastic coordinates, `ElementStress`)."""
import numpy as np
import pytest

from flexmbs.cosim import MechanismStepper
from flexmbs.outputs import ElementStress, NodePosition
from flexmbs.scene import load_scene
from test_reduction import reduced_data
from test_sensitivity import scene_data


@pytest.mark.parametrize('reduced', [False, True], ids=['nodal', 'reduced'])
def test_deformed_bodies_match_the_node_position_and_stress_outputs(reduced):
    scene = load_scene(reduced_data('flexible_pendulum') if reduced else scene_data('flexible_pendulum'))
    mechanism = MechanismStepper(scene, seeds=np.zeros((0, len(scene.design))))
    mechanism.do_step(0.0, 0.05)
    xyz, elements, stress = mechanism.deformed_bodies()['beam']
    body = next(b for b in mechanism.built.system.bodies if b.name == 'beam')
    stepper, built = mechanism.stepper, mechanism.built
    nodes = [n for n in range(len(body.mesh.nodes)) if not reduced or n in (0, 1)]   # reduced: interface nodes
    for node in nodes:
        np.testing.assert_allclose(xyz[node], NodePosition('n', body, node).values(stepper, built), rtol=0, atol=1e-14)
    assert np.linalg.norm(NodePosition('n', body, 1).displacement(stepper.q)) > 1e-6   # the check sees u
    np.testing.assert_array_equal(elements, body.mesh.elements)
    np.testing.assert_allclose(stress, ElementStress('s', body).values(stepper, built), rtol=1e-14)
    assert stress.max() > 1e5
