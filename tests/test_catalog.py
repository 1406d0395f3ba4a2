"""The object catalogue: a lab's STL with its mass and CoM (or slots), refused with one line when
wrong, through the twin's physics, and recorded in the session."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
import trimesh
from typer.testing import CliRunner

from comgrasp.catalog import Catalog, CatalogError, object_record, open_catalog
from comgrasp.catalog.store import check_record
from comgrasp.cli import app
from comgrasp.sim.catalog_truth import notched_mesh
from comgrasp.sim.objects import describe
from comgrasp.transforms import rpy_matrix


def _bar_stl(path: Path, *, scale: float = 1000.0, length_m: float = 0.20) -> Path:
    """A 200 x 30 x 30 mm bar on the table face, written in mm (scale 1000) or m (scale 1)."""
    mesh = trimesh.creation.box(extents=(length_m, 0.03, 0.03))
    mesh.apply_translation((0.0, 0.0, 0.015))
    mesh.apply_scale(scale)
    mesh.export(path)
    return path


def _add(args: list[str]) -> tuple[int, str]:
    result = CliRunner().invoke(app, ["objects", "add", *args])
    return result.exit_code, result.output


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*")) if folder.exists() else []


def test_add_then_list_show_and_the_entry_reads_back(tmp_path: Path) -> None:
    stl = _bar_stl(tmp_path / "bar.stl")
    cat = tmp_path / "cat"
    code, out = _add(["bar_x", "--stl", str(stl), "--mass-kg", "0.25", "--catalog", str(cat),
                      "--slot", "end:0.07,0,0.015:0.1:0.01:0.02:z", "--filled", "end"])  # fmt: skip
    assert code == 0, out
    assert _files(cat) == ["bar_x.stl", "bar_x.yaml"]
    spec = Catalog(cat).spec("bar_x")
    # 250 g weighed with the pocket empty (its printed material absent), plus the 100 g slug
    pocket_m3 = math.pi * 0.01**2 * 0.02
    pocket_kg = 0.25 / (0.2 * 0.03 * 0.03 - pocket_m3) * pocket_m3
    assert spec.mass_kg == pytest.approx(0.35)
    assert spec.com_m[0] == pytest.approx((0.1 - pocket_kg) * 0.07 / 0.35, rel=1e-6)
    empty = Catalog(cat).spec("bar_x", filled=[])
    assert empty.mass_kg == pytest.approx(0.25)
    assert empty.com_m[0] == pytest.approx(-pocket_kg * 0.07 / 0.25, rel=1e-6)
    listed = CliRunner().invoke(app, ["objects", "list", "--catalog", str(cat)])
    assert listed.exit_code == 0 and listed.output.splitlines()[-1].startswith("bar_x")
    shown = CliRunner().invoke(
        app, ["objects", "show", "bar_x"], env={"COMGRASP_OBJECTS": str(cat)}
    )
    assert shown.exit_code == 0, shown.output
    record = json.loads(shown.output)["record"]
    assert record["stl_sha256"] == spec.stl_sha256 and record["filled"] == ["end"]
    sim = CliRunner().invoke(app, ["sim", "objects", "--catalog", str(cat)])
    assert sim.output.splitlines()[-1].split()[0] == "bar_x"


def test_builtins_are_entries_of_the_same_format() -> None:
    cat = open_catalog(None)
    assert cat.names()[:3] == ["bar_a_center", "bar_a_left", "bar_a_right"]
    entry = cat.entry("bar_a_left")
    assert entry.filled == ("left",) and entry.collision == "boxes"
    assert len(cat.stl_sha256("bar_a_left")) == 64
    assert cat.find_sha256(cat.stl_sha256("tee_a")).geometry_id == "tee_a"  # type: ignore[union-attr]


def _bad_cases(tmp_path: Path) -> list[tuple[list[str], str]]:
    good = _bar_stl(tmp_path / "good.stl")
    open_box = trimesh.creation.box(extents=(200.0, 30.0, 30.0))
    open_box.apply_translation((0.0, 0.0, 15.0))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    open_box.export(tmp_path / "open.stl")
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [100, 0, 0], [0, 30, 0]],
                           faces=[[0, 1, 2], [0, 2, 1]],
                           process=False)  # fmt: skip
    flat.export(tmp_path / "flat.stl")
    huge = _bar_stl(tmp_path / "huge.stl", scale=1.0, length_m=250.0)
    base = ["--catalog", str(tmp_path / "cat")]
    return [(args + base, want) for args, want in [
        (["o", "--stl", str(tmp_path / "open.stl"), "--mass-kg", "0.2", "--com-m", "0,0,0.015"],
         "not watertight"),
        (["o", "--stl", str(tmp_path / "flat.stl"), "--mass-kg", "0.2", "--com-m", "0,0,0"],
         "watertight|no volume"),
        (["o", "--stl", str(huge), "--units", "m", "--mass-kg", "0.2", "--com-m", "0,0,0.015"],
         "are the units"),
        (["o", "--stl", str(good), "--mass-kg", "0.2", "--com-m", "0.3,0,0.015"], "outside"),
        (["o", "--stl", str(good), "--mass-kg", "-0.2", "--com-m", "0,0,0.015"], "positive"),
        (["o", "--stl", str(good), "--mass-kg", "0.2", "--slot", "s:0.5,0,0.015:0.1:0.01:0.02:z"],
         "slot s .* outside"),
        (["o", "--stl", str(tmp_path / "missing.stl"), "--mass-kg", "0.2", "--com-m", "0,0,0"],
         "no such STL"),
        (["bar_a_center", "--stl", str(good), "--mass-kg", "0.2", "--com-m", "0,0,0.015"],
         "taken by a built-in"),
        (["..", "--stl", str(good), "--mass-kg", "0.2", "--com-m", "0,0,0.015"],
         "starting with a letter"),
        ([".cache", "--stl", str(good), "--mass-kg", "0.2", "--com-m", "0,0,0.015"],
         "starting with a letter"),
    ]]  # fmt: skip


def test_bad_input_is_one_line_naming_the_file_and_nothing_is_written(tmp_path: Path) -> None:
    import re

    for args, want in _bad_cases(tmp_path):
        result = CliRunner().invoke(app, ["objects", "add", *args])
        assert result.exit_code != 0, (args, result.output)
        text = (result.output or "") + str(result.exception or "")
        assert re.search(want, text), (args, text)
        assert "Traceback" not in result.output
        assert _files(tmp_path / "cat") == [], args


def test_bad_input_through_the_cli_is_exit_2_with_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    huge = _bar_stl(tmp_path / "huge.stl", scale=1.0, length_m=250.0)
    cmd = [sys.executable, "-m", "comgrasp.cli", "objects", "add", "o", "--stl", str(huge),
           "--units", "m", "--mass-kg", "0.2", "--com-m", "0,0,0.015", "--catalog",
           str(tmp_path / "cat")]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and str(huge) in lines[0] and "250 m long" in lines[0], done.stderr
    assert not (tmp_path / "cat").exists()


def test_an_stl_changed_after_add_or_since_a_session_is_named(tmp_path: Path) -> None:
    cat = tmp_path / "cat"
    code, out = _add(["bar_x", "--stl", str(_bar_stl(tmp_path / "bar.stl")), "--mass-kg", "0.2",
                      "--com-m", "0,0,0.015", "--catalog", str(cat)])  # fmt: skip
    assert code == 0, out
    catalog = Catalog(cat)
    record = object_record(catalog.spec("bar_x"), catalog)
    assert check_record(record, catalog, where="s").name == "bar_x"
    _bar_stl(cat / "bar_x.stl", length_m=0.21)  # edited in place
    with pytest.raises(CatalogError, match=r"bar_x\.yaml: bar_x\.stl changed since"):
        Catalog(cat).spec("bar_x")
    with pytest.raises(
        CatalogError, match=f"changed since the session used it .*{record['stl_sha256']}"
    ):
        check_record(record, Catalog(cat), where="s")  # the entry's own hash is not the file's
    (cat / "bar_x.stl").unlink()
    with pytest.raises(CatalogError, match="cannot be read"):
        Catalog(cat).spec("bar_x")
    gone = dict(record, stl_sha256="0" * 64, name="other")
    with pytest.raises(CatalogError, match="no mesh with sha256 0000"):
        check_record(gone, Catalog(cat), where="s")


def _grasp(spec, x_m: float, cache: Path | None = None):  # type: ignore[no-untyped-def]
    from comgrasp.sim.physics import PhysicsParams, execute_grasp

    grasp = np.eye(4)
    grasp[:3, :3] = rpy_matrix(math.pi, 0.0, math.pi)
    grasp[:3, 3] = (x_m, float(spec.com_m[1]), float(spec.com_m[2]))
    safe = grasp.copy()
    safe[2, 3] += 0.10
    return execute_grasp(spec, base_from_object=np.eye(4), base_from_tcp_safe=safe,
                         base_from_tcp_grasp=grasp, params=PhysicsParams(),
                         collision_cache=cache)  # fmt: skip


def test_an_imported_object_hangs_and_tips_like_the_builtins(tmp_path: Path) -> None:
    """Lever arm vs tilt: near the CoM it holds, off it the weight's side sags, and the sign
    of the pitch flips across the CoM (as tests/test_physics.py checks for the built-ins)."""
    cat = tmp_path / "cat"
    code, out = _add(["bar_w", "--stl", str(_bar_stl(tmp_path / "bar.stl")), "--mass-kg", "0.10",
                      "--slot", "w:-0.07,0,0.015:0.15:0.008:0.02:z", "--filled", "w",
                      "--catalog", str(cat)])  # fmt: skip
    assert code == 0, out
    spec = Catalog(cat).spec("bar_w")
    assert spec.collision == "convex"
    com_x = float(spec.com_m[0])
    assert com_x < -0.03
    near = _grasp(spec, com_x)
    assert not near.dropped and abs(near.pitch_in_hand_deg) < 2.0
    before = _grasp(spec, com_x - 0.03).pitch_in_hand_deg
    after = _grasp(spec, com_x + 0.03).pitch_in_hand_deg
    assert abs(before) > 0.5 and abs(after) > 0.5 and np.sign(before) == -np.sign(after)
    far = _grasp(spec, com_x + 0.09)
    assert far.dropped or abs(far.pitch_in_hand_deg) > 10.0


def test_a_concave_part_collides_as_cached_convex_pieces(tmp_path: Path) -> None:
    from comgrasp.sim import collision

    stl = tmp_path / "notched.stl"
    notched_mesh().export(stl)
    cat = tmp_path / "cat"
    code, out = _add(["notched", "--stl", str(stl), "--units", "m", "--mass-kg", "0.15",
                      "--com-m", "0.01,0.0,0.015", "--catalog", str(cat)])  # fmt: skip
    assert code == 0, out
    spec = Catalog(cat).spec("notched")
    assert not collision.is_convex(spec.mesh)
    collision._MEMORY.clear()
    pieces = collision.convex_pieces(spec, Catalog(cat).cache_dir())
    assert len(pieces) > 1
    cached = list((cat / ".cache").glob("*.json"))
    assert len(cached) == 1 and spec.stl_sha256 not in cached[0].name  # keyed with the params
    collision._MEMORY.clear()
    again = collision.convex_pieces(spec, Catalog(cat).cache_dir())
    assert all(np.array_equal(a, b) for a, b in zip(pieces, again, strict=True))
    collision._MEMORY.clear()  # a second fresh decomposition writes the same bytes
    collision.convex_pieces(spec, tmp_path / "other_cache")
    assert (tmp_path / "other_cache" / cached[0].name).read_bytes() == cached[0].read_bytes()
    # a damaged cache file (one vertex changed, its checksum not) is decomposed again, not used
    damaged = (
        cached[0].read_text(encoding="utf-8").replace("[", "[9.0, ", 3).replace("[9.0, ", "[", 2)
    )
    cached[0].write_text(damaged, encoding="utf-8")
    collision._MEMORY.clear()
    healed = collision.convex_pieces(spec, Catalog(cat).cache_dir())
    assert all(np.array_equal(a, b) for a, b in zip(pieces, healed, strict=True))
    assert cached[0].read_bytes() == (tmp_path / "other_cache" / cached[0].name).read_bytes()
    held = _grasp(spec, 0.01, Catalog(cat).cache_dir())
    assert not held.dropped  # the pads find the part's surface, not its hull's


def test_a_twin_session_records_the_catalogue_entry(tmp_path: Path) -> None:
    from comgrasp.dataset.session import open_session
    from comgrasp.sim.cell import TwinConfig, run_twin_session

    cat = tmp_path / "cat"
    code, out = _add(["bar_x", "--stl", str(_bar_stl(tmp_path / "bar.stl")), "--mass-kg", "0.2",
                      "--com-m", "0.02,0,0.015", "--catalog", str(cat),
                      "--friction", "sliding=0.6"])  # fmt: skip
    assert code == 0, out
    catalog = Catalog(cat)
    session = run_twin_session(
        TwinConfig(object_id="bar_x", trials=2, validate=0, seed=211, catalog=catalog,
                   distractors=False),
        tmp_path / "s",
    )  # fmt: skip
    opened = open_session(session.path)
    record = opened.metadata["comgrasp.object"]["catalog_entry"]
    assert record["name"] == "bar_x" and record["stl_sha256"] == catalog.stl_sha256("bar_x")
    assert record["com_m"] == pytest.approx([0.02, 0.0, 0.015])
    assert opened.config["twin"]["physics"]["friction_sliding"] == 0.6
    assert "mesh/bar_x.stl" in opened.attachments
    truth = opened.trials["com_x_obj_true_m"].to_list()
    assert all(abs(abs(v) - 0.02) < 0.005 for v in truth)
    assert describe(catalog.spec("bar_x"))["mass_kg"] == pytest.approx(0.2)


def test_a_session_without_its_mesh_finds_it_in_the_catalogue_by_hash(tmp_path: Path) -> None:
    from comgrasp.reports.mesh import object_mesh, with_catalog_mesh

    cat = tmp_path / "cat"
    code, out = _add(["bar_x", "--stl", str(_bar_stl(tmp_path / "bar.stl")), "--mass-kg", "0.2",
                      "--com-m", "0,0,0.015", "--catalog", str(cat)])  # fmt: skip
    assert code == 0, out
    catalog = Catalog(cat)
    info = {"object_id": "bar_x", "catalog_entry": object_record(catalog.spec("bar_x"), catalog)}
    found = object_mesh(with_catalog_mesh({}, info, cat), info)
    assert found is not None and found[0] == "mesh/bar_x.stl"
    assert np.allclose(found[1].reshape(-1, 3).max(axis=0), [0.1, 0.015, 0.03], atol=1e-6)
    with pytest.raises(CatalogError, match=info["catalog_entry"]["stl_sha256"]):
        with_catalog_mesh({}, info, None)  # the built-ins alone do not hold it
    assert with_catalog_mesh({"mesh/a.stl": b"x"}, info, None) == {"mesh/a.stl": b"x"}


def test_the_lab_file_names_the_object_by_catalogue_entry(tmp_path: Path) -> None:
    from comgrasp.errors import RecorderError
    from comgrasp.recorder.ros2_config import load_lab_config

    cat = tmp_path / "objects"
    code, out = _add(["bar_w", "--stl", str(_bar_stl(tmp_path / "bar.stl")), "--mass-kg", "0.10",
                      "--slot", "w:-0.07,0,0.015:0.15:0.008:0.02:z",
                      "--catalog", str(cat)])  # fmt: skip
    assert code == 0, out
    lab = tmp_path / "lab.yaml"
    lab.write_text("session:\n  catalog: objects\n  object: {entry: bar_w, filled: [w]}\n")
    config = load_lab_config(lab)
    twin_like = Catalog(cat).spec("bar_w", ["w"])
    assert config.object_info["catalog_entry"] == object_record(twin_like, Catalog(cat))
    assert config.object_info["com_m"] == pytest.approx(list(twin_like.com_m))
    assert config.session_config["object_id"] == "bar_w"
    lab.write_text("session:\n  catalog: objects\n  object: {entry: bar_w, filled: [nope]}\n")
    with pytest.raises(RecorderError, match=r"lab\.yaml: .*no slot nope"):
        load_lab_config(lab)


def test_record_refuses_an_unknown_object_before_writing(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["record", "--sim", "--object", "nope", "--out", str(tmp_path / "s"), "--trials", "1"]
    )
    assert result.exit_code != 0
    assert "unknown object 'nope'" in str(result.exception) + result.output
    assert not (tmp_path / "s").exists()


def test_grasps_export_checks_the_object_against_the_catalogue(tmp_path: Path) -> None:
    from comgrasp.sim.cell import TwinConfig, run_twin_session

    cat = tmp_path / "cat"
    code, out = _add(["bar_x", "--stl", str(_bar_stl(tmp_path / "bar.stl")), "--mass-kg", "0.2",
                      "--com-m", "0.02,0,0.015", "--catalog", str(cat)])  # fmt: skip
    assert code == 0, out
    session = run_twin_session(
        TwinConfig(object_id="bar_x", trials=2, validate=0, seed=212, catalog=Catalog(cat),
                   distractors=False),
        tmp_path / "s",
    ).path  # fmt: skip
    sha = Catalog(cat).stl_sha256("bar_x")
    good = tmp_path / "g.json"
    done = CliRunner().invoke(
        app, ["grasps", "export", str(session), "--out", str(good), "--catalog", str(cat)]
    )
    assert done.exit_code == 0, done.output
    assert "bar_x" in json.loads(good.read_text())["objects"]
    (tmp_path / "other").mkdir()  # a catalogue without bar_x: the session's own mesh serves
    done = CliRunner().invoke(
        app, ["grasps", "export", str(session), "--out", str(tmp_path / "o.json"),
              "--catalog", str(tmp_path / "other")],
    )  # fmt: skip
    assert done.exit_code == 0, done.output
    # the lab reprints the part longer: the session's grasps are not in its frame any more
    _bar_stl(cat / "bar_x.stl", length_m=0.21)
    bad = tmp_path / "b.json"
    for env in ({}, {"COMGRASP_OBJECTS": str(cat)}):
        args = ["grasps", "export", str(session), "--out", str(bad)]
        done = CliRunner().invoke(app, args + ([] if env else ["--catalog", str(cat)]), env=env)
        assert isinstance(done.exception, CatalogError), done.output  # the CLI: exit 2
        text = str(done.exception)
        assert len(text.splitlines()) == 1 and sha in text and str(session) in text, text
        assert not bad.exists()


class _WithoutMeshes:
    """A session as a lab records it: no mesh attached, only the catalogue entry."""

    def __init__(self, session: Any) -> None:
        self._session = session

    def __getattr__(self, name: str) -> Any:
        return getattr(self._session, name)

    @property
    def attachments(self) -> dict[str, bytes]:
        return {k: v for k, v in self._session.attachments.items() if not k.startswith("mesh/")}


def test_replay_perception_finds_a_lab_sessions_mesh_by_hash(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import comgrasp.dataset.session as session_module
    from comgrasp.analysis.perception.replay import replay_perception
    from comgrasp.sim.cell import TwinConfig, run_twin_session

    cat = tmp_path / "cat"
    code, out = _add(["bar_x", "--stl", str(_bar_stl(tmp_path / "bar.stl")), "--mass-kg", "0.2",
                      "--com-m", "0.02,0,0.015", "--catalog", str(cat)])  # fmt: skip
    assert code == 0, out
    path = run_twin_session(
        TwinConfig(object_id="bar_x", trials=1, validate=0, seed=213, catalog=Catalog(cat),
                   distractors=False),
        tmp_path / "s",
    ).path  # fmt: skip
    lab = _WithoutMeshes(session_module.open_session(path))
    monkeypatch.setattr(session_module, "open_sessions", lambda paths: [lab])
    monkeypatch.delenv("COMGRASP_OBJECTS", raising=False)
    sha = Catalog(cat).stl_sha256("bar_x")
    with pytest.raises(CatalogError, match=sha):  # the built-ins alone do not hold it
        replay_perception([path])
    monkeypatch.setenv("COMGRASP_OBJECTS", str(cat))
    found = replay_perception([path]).detections.filter(pl.col("selected"))
    assert found["object_id"].to_list() == ["bar_x"]
    assert found["translation_error_m"][0] < 0.004
