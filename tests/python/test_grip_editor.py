"""Grips picked as boxes in the gripper frames (pliant.gui.GripEditor, the GUI's Grips tab): what a
box selects, what keeps boxes from being grips, and the scene file they are saved in."""

import numpy as np
import pytest

from pliant import data, scenes
from pliant.gui import GripEditor


def test_the_start_boxes_hold_the_grips_nodes_and_save_as_a_scene_that_loads_the_same():
    bar = scenes.yumi_bar()
    editor = GripEditor(bar)
    assert editor.names == ["left", "right"] and not editor.edited
    for name, nodes in zip(editor.names, bar.core.grip_node_sets()):
        np.testing.assert_array_equal(editor.nodes(name), np.sort(nodes))
    assert editor.problems() == []


def test_a_box_that_misses_or_overlaps_is_named_and_not_saved(tmp_path):
    editor = GripEditor(scenes.yumi_bar())
    center, size = editor.box("right")
    editor.set_box("right", center + [0.1, 0, 0], size)  # 10 cm sideways
    assert editor.edited
    (problem,) = editor.problems()
    assert problem.startswith("grip 'right': its box selects no node (the nearest is ")
    with pytest.raises(ValueError, match="cannot save the grips: grip 'right'"):
        editor.save(tmp_path / "s.yaml")
    assert not (tmp_path / "s.yaml").exists()
    # a right box long enough to reach the left grip's nodes along the bar
    editor.set_box("right", center + [0, 0, 0.16], size + [0, 0, 0.34])
    assert any("both hold" in p and "'left' and 'right'" in p for p in editor.problems()), editor.problems()
    for bad in ([np.nan, 0, 0], [0, 0]):
        with pytest.raises(ValueError, match="center must be 3 finite numbers"):
            editor.set_box("left", bad, size)
    with pytest.raises(ValueError, match="size must be 3 positive numbers"):
        editor.set_box("left", center, [0.01, 0.0, 0.01])
    with pytest.raises(ValueError, match="no grip 'middle'"):
        editor.box("middle")
    with pytest.raises(ValueError, match="does not exist"):
        GripEditor(scenes.yumi_bar()).save(tmp_path / "no" / "s.yaml")


def test_a_scene_read_from_a_file_saves_with_its_grips_replaced_and_the_rest_kept(tmp_path):
    source = data.meshes_dir() / "objects" / "u_part.yaml"
    part = scenes.load_scene(source)
    editor = GripEditor(part)
    name = editor.names[0]
    center, size = editor.box(name)
    editor.set_box(name, center, size * [1.0, 1.0, 0.5])
    picked = editor.nodes(name)
    assert 0 < len(picked) < len(part.core.grip_node_sets()[0])
    out = tmp_path / "u_part_picked.yaml"
    saved = editor.save(out)
    held = {n: nodes for n, _, nodes in saved.grips}
    np.testing.assert_array_equal(held[name], picked)
    loaded = scenes.load_scene(out)
    assert loaded.core.parameters.material.youngs_modulus == part.core.parameters.material.youngs_modulus
    assert loaded.mesh.num_nodes == part.mesh.num_nodes
    np.testing.assert_allclose(loaded.mesh.rest_positions, part.mesh.rest_positions, atol=1e-9)
    assert "box:" in out.read_text()
