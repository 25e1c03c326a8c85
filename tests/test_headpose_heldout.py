"""The held-out head family: used for measuring only, built without the simulator's person."""

import numpy as np
import pytest
from test_architecture import import_graph

from headadapt_cli.headpose.heldout import heldout_frames, heldout_heads

HELDOUT = "headadapt_cli.headpose.heldout"


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def _reach(graph, start):
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        for t in graph.get(m, ()):
            if t not in seen:
                seen.add(t)
                todo.append(t)
    return seen


def test_no_module_of_the_package_imports_the_heldout_family(graph):
    # training, the shape model, the settings' tuning and validation, the estimator: nothing
    # reaches it, directly or through another module
    users = sorted(m for m in graph if HELDOUT in _reach(graph, m))
    assert users == []
    assert "headadapt_cli.headpose.training" in graph and "headadapt_cli.headpose.simshape" in graph


def test_the_heldout_family_shares_no_code_with_the_training_heads(graph):
    reached = _reach(graph, HELDOUT)
    training = {"headadapt_cli.sim.person", "headadapt_cli.sim.render",
                "headadapt_cli.sim.scenario",
                "headadapt_cli.headpose.scenes", "headadapt_cli.headpose.simshape",
                "headadapt_cli.headpose.shape", "headadapt_cli.headpose.trainset",
                "headadapt_cli.headpose.train", "headadapt_cli.headpose.training"}
    assert reached & training == set()
    assert "headadapt_cli.sim.kinect" in reached           # the same depth camera model


def test_a_heldout_frame_shows_a_head_where_its_pose_says():
    fr = next(heldout_frames(1, 3, 1, width=320, height=240, angles_deg=(0.0, 0.0, 0.0),
                             noise=False))
    c = fr.T_cam_head[:3]
    K = fr.intrinsics
    v, u = np.nonzero(fr.head_mask)
    assert v.size > 500
    z = fr.depth_m[v, u]
    # a head facing along the optical axis: the nearest head point (the nose) lies 8-16 cm
    # before the centre, straight ahead of it
    k = int(np.argmin(z))
    assert abs(u[k] - (K.cx + K.fx * c[0] / z[k])) < 4
    assert 0.08 < c[2] - z[k] < 0.16
    # heads differ: scale, hair, accessories drawn per head
    heads = heldout_heads(20, 3)
    assert len({h.hair for h in heads}) >= 3 and np.ptp([h.scale for h in heads]) > 0.1
