"""The twin's object set: geometry, ground truth, STL bytes and the ``sim objects`` command."""

from __future__ import annotations

import io
import json
import struct

import numpy as np
import open3d as o3d
import pytest
import trimesh
from typer.testing import CliRunner

from comgrasp.cli import app
from comgrasp.errors import ComgraspError
from comgrasp.sim import objects


def test_catalogue_is_deterministic_and_covers_the_thesis_set() -> None:
    cat = objects.catalogue()
    assert list(cat) == objects.object_ids() == list(objects.catalogue())
    single: dict[str, set[str]] = {}
    multi: dict[str, set[str]] = {}
    for spec in cat.values():
        family = single if spec.family == "single-axis" else multi
        assert spec.family in ("single-axis", "multi-axis")
        family.setdefault(spec.geometry_id, set()).add(spec.object_id)
    assert len(single) >= 2 and all(len(ids) >= 2 for ids in single.values())
    assert len(multi) >= 2
    assert objects.DEFAULT_MAJOR_AXIS_OBJECT in cat and objects.DEFAULT_GRID_OBJECT in cat


@pytest.mark.parametrize("object_id", objects.object_ids())
def test_meshes_are_closed_and_sized_for_the_gripper(object_id: str) -> None:
    spec = objects.get_object(object_id)
    mesh = spec.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0.0
    lo, hi = mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-12)  # lies on the table face
    assert (lo[0] + hi[0]) / 2.0 == pytest.approx(0.0, abs=1e-9)  # footprint centred
    assert (lo[1] + hi[1]) / 2.0 == pytest.approx(0.0, abs=1e-9)
    length = hi[0] - lo[0]
    assert 0.18 <= length <= 0.30
    assert length >= hi[1] - lo[1]  # x is the long axis
    assert 0.020 <= hi[2] - lo[2] <= 0.040
    # ground truth: positive definite inertia obeying the triangle inequality
    eig = np.linalg.eigvalsh(spec.inertia_kgm2)
    assert np.all(eig > 0.0)
    assert eig[0] + eig[1] >= eig[2] * (1.0 - 1e-9)
    assert np.allclose(spec.inertia_kgm2, spec.inertia_kgm2.T)


def test_weights_are_torque_heavy_and_move_the_com() -> None:
    centre = objects.get_object("handle_b_center")
    left = objects.get_object("handle_b_left")
    right = objects.get_object("handle_b_right")
    assert centre.com_m[0] == pytest.approx(0.0, abs=1e-9)
    assert left.com_m[0] == pytest.approx(-right.com_m[0], abs=1e-9)
    assert left.com_m[0] < -0.03
    bar = [objects.get_object(f"bar_a_{k}") for k in ("left", "center", "right")]
    xs = [b.com_m[0] for b in bar]
    assert xs[0] < xs[1] < xs[2]
    assert xs[2] - xs[0] > 0.06  # the slots move the CoM by more than an action spacing
    for spec in bar:
        slots = objects.weight_slots(spec.object_id)
        slug = sum(objects.STEEL_DENSITY_KG_M3 * s.volume_m3 for s, filled in slots if filled)
        assert 0.05 <= slug <= 0.15
        assert 0.04 <= spec.mass_kg - slug <= 0.08  # the printed body


def _tensor(array: np.ndarray) -> o3d.core.Tensor:
    return o3d.core.Tensor.from_numpy(np.ascontiguousarray(array)).clone()


def _inside_slot(points: np.ndarray, slot: objects.WeightSlot) -> np.ndarray:
    d = points - np.asarray(slot.centre_m)
    if slot.axis == "x":
        radial = np.hypot(d[:, 1], d[:, 2])
        axial = np.abs(d[:, 0])
    else:
        radial = np.hypot(d[:, 0], d[:, 1])
        axial = np.abs(d[:, 2])
    inside: np.ndarray = (radial <= slot.radius_m) & (axial <= slot.length_m / 2.0)
    return inside


@pytest.mark.parametrize("object_id", ["bar_a_left", "tee_a"])
def test_ground_truth_matches_a_monte_carlo_estimate(object_id: str) -> None:
    """Mass, CoM and inertia agree with an independent density integral (no trimesh)."""
    spec = objects.get_object(object_id)
    lo, hi = spec.mesh.bounds
    rng = np.random.default_rng(3)
    n = 400_000
    pts = rng.uniform(lo, hi, size=(n, 3))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        _tensor(spec.mesh.vertices.astype(np.float32)), _tensor(spec.mesh.faces.astype(np.uint32))
    )
    inside = scene.compute_occupancy(_tensor(pts.astype(np.float32)), nsamples=3)
    density = np.where(inside.numpy() > 0.5, objects.BODY_DENSITY_KG_M3, 0.0)
    for slot, filled in objects.weight_slots(object_id):
        in_slot = _inside_slot(pts, slot)
        density[in_slot] = objects.STEEL_DENSITY_KG_M3 if filled else 0.0
    cell = float(np.prod(hi - lo)) / n
    w = density * cell
    mass = float(w.sum())
    com = (w[:, None] * pts).sum(axis=0) / mass
    d = pts - com
    inertia = np.einsum(
        "n,nij->ij", w, (d * d).sum(1)[:, None, None] * np.eye(3) - d[:, :, None] * d[:, None, :]
    )
    assert mass == pytest.approx(spec.mass_kg, rel=0.02)
    assert np.allclose(com, spec.com_m, atol=0.002)
    assert np.allclose(inertia, spec.inertia_kgm2, atol=0.03 * float(np.max(spec.inertia_kgm2)))


def test_stl_bytes_are_deterministic_binary_and_faithful() -> None:
    spec = objects.get_object("bar_a_center")
    data = objects.write_stl(spec)
    assert data == objects.write_stl(objects.get_object("bar_a_center"))
    (count,) = struct.unpack("<I", data[80:84])
    assert count == len(spec.mesh.faces) and len(data) == 84 + 50 * count
    loaded = trimesh.load(io.BytesIO(data), file_type="stl")
    assert isinstance(loaded, trimesh.Trimesh)
    assert loaded.is_watertight
    assert loaded.volume == pytest.approx(spec.mesh.volume, rel=1e-5)
    # same geometry, same triangles (the 80-byte header names the object)
    assert objects.write_stl(objects.get_object("bar_a_left"))[80:] == data[80:]
    assert objects.write_stl(objects.get_object("tee_a")) != data


def test_unknown_object_lists_the_known_ids() -> None:
    with pytest.raises(objects.UnknownObjectError) as info:
        objects.get_object("nope")
    assert isinstance(info.value, ComgraspError) and isinstance(info.value, ValueError)
    for oid in objects.object_ids():
        assert oid in str(info.value)


def test_describe_is_plain_json() -> None:
    spec = objects.get_object("hammer_a")
    d = objects.describe(spec)
    text = json.dumps(d, allow_nan=False, sort_keys=True)
    back = json.loads(text)
    assert back["object_id"] == "hammer_a" and back["mesh"] == "mesh/hammer_a.stl"
    assert back["mass_kg"] == pytest.approx(spec.mass_kg)
    assert np.allclose(back["com_m"], spec.com_m)
    assert sum(1 for w in back["weights"] if w["filled"]) == len(spec.weights)


def test_spec_rejects_bad_ground_truth() -> None:
    spec = objects.get_object("tee_a")
    with pytest.raises(ValueError, match="mass"):
        objects.ObjectSpec("x", "single-axis", spec.mesh, -1.0, spec.com_m, spec.inertia_kgm2)
    with pytest.raises(ValueError, match="positive"):
        objects.WeightSlot("s", (0.0, 0.0, 0.0), 0.0, 0.01, "x")
    with pytest.raises(ValueError, match="upper > lower"):
        objects.box_union_mesh([((0.0, 0.0, 0.0), (0.0, 1.0, 1.0))])


def test_sim_objects_command_lists_one_id_per_line() -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["sim", "objects"])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert [line.split()[0] for line in lines] == objects.object_ids()
    result = runner.invoke(app, ["sim", "objects", "--json"])
    assert result.exit_code == 0, result.output
    details = json.loads(result.output)
    assert [d["object_id"] for d in details] == objects.object_ids()
    for key in (
        "family",
        "geometry_id",
        "mass_kg",
        "com_m",
        "inertia_kgm2",
        "dimensions_m",
        "weights",
    ):
        assert all(key in d for d in details)
