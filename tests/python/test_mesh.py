"""Meshes through the bindings: validation, generators, shipped meshes, files."""

import numpy as np
import pytest

import pliant
from pliant.io import MeshFormatError

UNIT = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)


def test_validation_names_the_element():
    with pytest.raises(ValueError, match="element 0 is inverted"):
        pliant.TetMesh(UNIT, np.array([[0, 2, 1, 3]]))
    flat = UNIT.copy()
    flat[3] = [0.3, 0.3, 0.0]
    with pytest.raises(ValueError, match="element 0 is degenerate"):
        pliant.TetMesh(flat, np.array([[0, 1, 2, 3]]))
    with pytest.raises(ValueError, match="references node 7"):
        pliant.TetMesh(UNIT, np.array([[0, 1, 2, 7]]))
    nan = UNIT.copy()
    nan[1, 1] = np.nan
    with pytest.raises(ValueError, match="node 1 has a non-finite"):
        pliant.TetMesh(nan, np.array([[0, 1, 2, 3]]))


def test_shipped_meshes_match_their_recipes():
    from pliant.meshgen import RECIPES

    for name, (make, _) in RECIPES.items():
        fresh = make()
        shipped = pliant.load_mesh(pliant.data.mesh_path(name), regions=bool(fresh.region_names))
        np.testing.assert_array_equal(shipped.tets, fresh.tets)
        assert list(shipped.region_names) == list(fresh.region_names)
        np.testing.assert_array_equal(shipped.element_regions, fresh.element_regions)
        np.testing.assert_allclose(shipped.rest_positions, fresh.rest_positions, rtol=0, atol=0)
    bar = pliant.default_bar()
    assert bar.num_tets == 1458
    np.testing.assert_allclose(bar.bbox_max - bar.bbox_min, [0.32, 0.03, 0.03], atol=1e-15)
    frame = pliant.default_frame()
    assert frame.total_volume == pytest.approx((0.33**2 - 0.27**2) * 0.015, rel=1e-12)


@pytest.mark.parametrize("suffix", [".msh", ".vtu", ".mesh"])
def test_round_trip_every_format(tmp_path, suffix):
    mesh = pliant.make_box([0.1, 0.05, 0.02], [3, 2, 1])
    path = tmp_path / f"box{suffix}"
    pliant.save_mesh(path, mesh)
    back = pliant.load_mesh(path)
    np.testing.assert_array_equal(back.tets, mesh.tets)
    np.testing.assert_array_equal(back.rest_positions, mesh.rest_positions)


def test_load_mesh_reports_inverted_elements_and_can_fix_them(tmp_path):
    mesh = pliant.make_box([0.1, 0.05, 0.02], [2, 1, 1])
    tets = mesh.tets.copy()
    tets[3, [1, 2]] = tets[3, [2, 1]]
    path = tmp_path / "flipped.msh"
    pliant.io.write_tet_mesh(path, mesh.rest_positions, tets)
    with pytest.raises(ValueError, match=r"flipped\.msh.*element 3 is inverted"):
        pliant.load_mesh(path)
    fixed = pliant.load_mesh(path, fix_orientation=True)
    assert fixed.total_volume == pytest.approx(mesh.total_volume)


def test_malformed_file_is_a_format_error_with_line(tmp_path):
    path = tmp_path / "broken.mesh"
    path.write_text("MeshVersionFormatted 2\nDimension 3\nVertices\n2\n0 0 0 0\n1 x 0 0\nEnd\n")
    with pytest.raises(MeshFormatError) as info:
        pliant.load_mesh(path)
    assert info.value.line == 6
    assert "broken.mesh" in str(info.value)


def test_generators_accept_lists_and_check_them():
    assert pliant.make_box([1, 1, 1], [1, 1, 1]).num_tets == 6
    with pytest.raises(ValueError, match="3 values"):
        pliant.make_box([1, 1], [1, 1, 1])
    with pytest.raises(ValueError, match="no hole"):
        pliant.make_square_frame(0.1, 0.06)
    assert pliant.make_bar(6).num_tets == 11664


def test_surface_mesh_through_assimp(tmp_path):
    path = tmp_path / "tri.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    s = pliant.load_surface_mesh(str(path))
    assert s.faces.shape == (4, 3) and s.vertices.shape == (4, 3)
    with pytest.raises(ValueError, match="missing.stl"):
        pliant.load_surface_mesh(str(tmp_path / "missing.stl"))
