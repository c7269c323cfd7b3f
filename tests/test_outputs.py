"""Tests of phenoskel.outputs: a command writes only inside its --out and never over user data."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from phenoskel import outputs
from phenoskel.outputs import (
    MANIFEST,
    OutputError,
    check_out,
    check_out_file,
    output_path,
    read_manifest,
    result_folder,
    resumable_folder,
    safe_output_name,
    write_manifest,
)


def _tree(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` with its content: what must stay untouched."""
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def scan(tmp_path):
    folder = tmp_path / "scan"
    (folder / "frames" / "side_00").mkdir(parents=True)
    (folder / "scan.json").write_text('{"name": "scan"}')
    (folder / "frames" / "side_00" / "left.png").write_bytes(b"raw image")
    return folder


def _own_result(folder: Path, command: str = "vine run") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    write_manifest(folder, command)
    (folder / "old.txt").write_text("previous result")
    return folder


def _build(out, **kwargs):
    with result_folder(out, **kwargs) as folder:
        (folder / "new.txt").write_text("new result")


def test_out_equal_to_the_input_is_refused_and_the_input_kept(scan):
    before = _tree(scan)
    with pytest.raises(OutputError, match="is the input"):
        _build(scan, command="vine run", inputs=[scan])
    with pytest.raises(OutputError, match="is the input"):
        resumable_folder(scan, command="vine batch", inputs=[scan], force=True)
    assert _tree(scan) == before and not list(scan.parent.glob(".*"))


def test_out_holding_an_input_is_refused(scan):
    parent = scan.parent
    with pytest.raises(OutputError, match="holds the input"):
        _build(parent, command="vine run", inputs=[scan / "frames" / "side_00" / "left.png"], force=True)
    assert (scan / "frames" / "side_00" / "left.png").read_bytes() == b"raw image"


def test_out_inside_an_input_is_refused(scan):
    with pytest.raises(OutputError, match="lies inside the input"):
        _build(scan / "results", command="vine run", inputs=[scan])
    with pytest.raises(OutputError, match="lies inside the input"):
        resumable_folder(scan / "frames" / "new", command="vine batch", inputs=[scan])
    assert not (scan / "results").exists() and not (scan / "frames" / "new").exists()


def test_foreign_folder_is_refused_even_with_force(tmp_path):
    mine = tmp_path / "my_thesis"
    mine.mkdir()
    (mine / "chapter1.tex").write_text("years of work")
    before = _tree(mine)
    for force in (False, True):
        with pytest.raises(OutputError, match="did not write"):
            _build(mine, command="vine run", force=force)
        with pytest.raises(OutputError, match="did not write"):
            resumable_folder(mine, command="synth vines", force=force)
    assert _tree(mine) == before


def test_a_hidden_file_alone_makes_a_folder_foreign(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / ".keep").write_text("")
    with pytest.raises(OutputError, match="did not write"):
        check_out(folder, command="demo")


def test_empty_folder_and_missing_folder_are_used(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    _build(empty, command="skeletonize")
    _build(tmp_path / "a" / "b" / "new", command="skeletonize")
    for folder in (empty, tmp_path / "a" / "b" / "new"):
        assert (folder / "new.txt").read_text() == "new result"
        assert read_manifest(folder)["command"] == "skeletonize"


def test_own_result_is_replaced_whole(tmp_path):
    out = _own_result(tmp_path / "result")
    _build(out, command="vine run")
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "new.txt"]  # old.txt is gone
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["command"] == "vine run" and manifest["phenoskel"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]  # no .partial, no .old


def test_other_commands_result_needs_force(tmp_path):
    out = _own_result(tmp_path / "result", command="seg predict")
    with pytest.raises(OutputError, match="'phenoskel seg predict'.*--force"):
        _build(out, command="vine run")
    assert (out / "old.txt").is_file()
    _build(out, command="vine run", force=True)
    assert not (out / "old.txt").exists() and read_manifest(out)["command"] == "vine run"


def test_out_that_is_a_file_is_refused(tmp_path):
    path = tmp_path / "table.csv"
    path.write_text("scan,weight\n")
    with pytest.raises(OutputError, match="is a file"):
        _build(path, command="vine pruning-weight", force=True)
    with pytest.raises(OutputError, match="is a file"):
        resumable_folder(path, command="vine batch", force=True)
    assert path.read_text() == "scan,weight\n"


def test_symlinked_out_is_followed(tmp_path, scan):
    target = _own_result(tmp_path / "real_result")
    link = tmp_path / "link"
    link.symlink_to(target)
    _build(link, command="vine run")
    assert link.is_symlink() and (link / "new.txt").is_file() and not (target / "old.txt").exists()
    to_scan = tmp_path / "link_to_scan"
    to_scan.symlink_to(scan)
    before = _tree(scan)
    with pytest.raises(OutputError, match="is the input"):
        _build(to_scan, command="vine run", inputs=[scan], force=True)
    with pytest.raises(OutputError, match="lies inside the input"):
        _build(to_scan / "result", command="vine run", inputs=[scan])
    assert _tree(scan) == before


def test_symlinked_input_is_followed(tmp_path, scan):
    link = tmp_path / "scan_link"
    link.symlink_to(scan)
    with pytest.raises(OutputError, match="is the input"):
        check_out(scan, command="vine run", inputs=[link])


def test_root_is_refused():
    with pytest.raises(OutputError, match="root"):
        check_out("/", command="demo", force=True)


def test_failed_block_keeps_the_old_result_and_leaves_nothing(tmp_path):
    out = _own_result(tmp_path / "result")
    with pytest.raises(RuntimeError, match="killed"):
        with result_folder(out, command="vine run") as folder:
            (folder / "half.txt").write_text("half")
            raise RuntimeError("killed half-way")
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "old.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]


def test_leftover_partial_is_cleaned_but_a_foreign_one_is_not(tmp_path):
    out = tmp_path / "result"
    leftover = _own_result(tmp_path / ".result.partial")  # what a killed run leaves
    _build(out, command="vine run")
    assert not leftover.exists() and (out / "new.txt").is_file()
    foreign = tmp_path / ".other.partial"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="in the way"):
        _build(tmp_path / "other", command="vine run")
    assert (foreign / "notes.txt").read_text() == "mine"


def test_leftover_partial_killed_while_being_marked_is_cleaned(tmp_path):
    out = tmp_path / "result"
    for leftover_files in ([], [f".{Path(MANIFEST).stem}.k3j2x1.json"]):  # killed before / while writing the manifest
        leftover = tmp_path / ".result.partial"
        leftover.mkdir()
        for name in leftover_files:
            (leftover / name).write_text('{"comm')
        _build(out, command="vine run")
        assert not leftover.exists() and (out / "new.txt").is_file()
    foreign = tmp_path / ".other.partial"
    foreign.mkdir()
    (foreign / f".{Path(MANIFEST).stem}.k3j2x1.json").write_text("{}")
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="in the way"):
        _build(tmp_path / "other", command="vine run")


def test_replacing_without_an_atomic_exchange(tmp_path, monkeypatch):
    monkeypatch.setattr(outputs, "_exchange", lambda a, b: False)
    out = _own_result(tmp_path / "result")
    _build(out, command="vine run")
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]


def test_resumable_folder_keeps_its_own_result(tmp_path):
    out = resumable_folder(tmp_path / "batch", command="vine batch")
    assert read_manifest(out)["command"] == "vine batch"
    (out / "vine_a").mkdir()
    (out / "vine_a" / "phenotypes.json").write_text("{}")
    again = resumable_folder(tmp_path / "batch", command="vine batch")
    assert again == out and (out / "vine_a" / "phenotypes.json").is_file()


def test_resumable_folder_replaces_another_commands_result_only_with_force(tmp_path):
    out = _own_result(tmp_path / "result", command="vine run")
    with pytest.raises(OutputError, match="--force"):
        resumable_folder(out, command="vine batch")
    resumable_folder(out, command="vine batch", force=True)
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST] and read_manifest(out)["command"] == "vine batch"


def test_a_broken_manifest_is_not_a_manifest(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / MANIFEST).write_text("not json")
    assert read_manifest(out) is None
    (out / MANIFEST).write_text('["vine run"]')
    assert read_manifest(out) is None
    with pytest.raises(OutputError, match="did not write"):
        check_out(out, command="vine run", force=True)


def test_check_out_file(tmp_path):
    table = tmp_path / "table.csv"
    table.write_text("x")
    with pytest.raises(OutputError, match="is the input"):
        check_out_file(table, inputs=[table], option="--save-model")
    with pytest.raises(OutputError, match="lies inside the input"):
        check_out_file(tmp_path / "data" / "model.json", inputs=[tmp_path / "data"])
    with pytest.raises(OutputError, match="is a folder"):
        check_out_file(tmp_path, inputs=[])
    assert check_out_file(tmp_path / "model.json", inputs=[table, None]) == (tmp_path / "model.json").resolve()


@pytest.mark.parametrize("name, expected", [
    ("side_00", "side_00"),
    ("cams01_3", "cams01_3"),
    ("..", "__"),
    (".hidden", "_hidden"),
    ("", "_"),
    ("a/b", "a_b"),
    ("..\\..\\windows", "___.._windows"),
    ("/etc/passwd", "_etc_passwd"),
    ("C:frame", "C_frame"),
    ("nul\x00byte\n", "nul_byte_"),
    ("vigne_é", "vigne_é"),
])
def test_safe_output_name(name, expected):
    assert safe_output_name(name) == expected


@pytest.mark.parametrize("name, expected", [
    ("vine_a/side_00", "vine_a/side_00"),
    ("/abs/frame", "abs/frame"),
    ("../../x", "__/__/x"),
    ("a//b/./c", "a/b/_/c"),
    ("/", "_"),
])
def test_safe_output_name_with_subfolders(name, expected):
    assert safe_output_name(name, subfolders=True) == expected


NASTY = ["..", "../..", "../../../etc/passwd", "/etc/passwd", "/", ".", "a/../../b", "..\\..\\x", "~/x",
         "a/./../../b", "\x00", "//server/share", "./../x", "x/..", "....//....//x"]


@pytest.mark.parametrize("subfolders", [False, True])
def test_no_output_path_leaves_its_folder(tmp_path, subfolders):
    folder = (tmp_path / "results" / "masks").resolve()
    for name in NASTY:
        for prefix, suffix in (("", ".png"), ("overlay_", ".png"), ("", "_color.png")):
            path = output_path(folder, name, prefix=prefix, suffix=suffix, subfolders=subfolders)
            assert folder in Path(os.path.abspath(path)).parents, (name, path)
            assert ".." not in path.relative_to(folder).parts


def test_safe_output_name_wants_a_string():
    with pytest.raises(TypeError):
        safe_output_name(3)
