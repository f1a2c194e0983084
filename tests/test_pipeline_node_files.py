"""What travels to and from a node without the driver's disk (straw3d.pipeline.node_files): pure
file and byte functions, no Ray."""

import io
import tarfile

import pytest

from straw3d.pipeline import node_files


def _tree(root, files: dict):
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


def test_an_input_folder_arrives_whole_or_with_only_the_files_named(tmp_path):
    src = _tree(tmp_path / "b0", {"berry.yaml": "id: b0\n", "mesh.obj": "v 0 0 0\n" * 1000, "qa/sheet.png": "x"})
    kwargs, outs, log = node_files.localise({"berry_dir": str(src), "staging": "/driver/staging", "log_path": "/d/l"},
                                          {"berry_dir": node_files.IN, "staging": node_files.OUT, "log_path": node_files.LOG},
                                          {"berry_dir": node_files.pack(src, ["berry.yaml", "mesh.obj"])}, tmp_path / "node")
    here = tmp_path / "node" / "in" / "berry_dir" / "b0"
    assert kwargs["berry_dir"] == str(here) and sorted(p.name for p in here.rglob("*")) == ["berry.yaml", "mesh.obj"]
    assert (here / "mesh.obj").read_text() == "v 0 0 0\n" * 1000
    assert kwargs["staging"] == str(outs["staging"]) and list(outs["staging"].iterdir()) == []
    assert kwargs["log_path"] == str(log)
    assert len(node_files.pack(src, ["mesh.obj"])) < 1000  # compressed (8 kB of text)
    whole = tmp_path / "whole"
    node_files.unpack(node_files.pack(src), whole)
    assert (whole / "b0" / "qa" / "sheet.png").read_text() == "x"


def test_outputs_are_installed_entry_by_entry_replacing_a_folder_whole(tmp_path):
    job_out = _tree(tmp_path / "node_out", {"b1/berry.yaml": "new", "b1/mesh.obj": "new mesh", "b1-000000.tar": "t"})
    dest = _tree(tmp_path / "berries", {"b1/berry.yaml": "old", "b1/stale.txt": "old", "b0/berry.yaml": "keep"})
    names = node_files.install(node_files.pack_folder_contents(job_out), dest)
    assert names == ["b1", "b1-000000.tar"]
    assert sorted(p.name for p in (dest / "b1").iterdir()) == ["berry.yaml", "mesh.obj"]  # replaced, not merged
    assert (dest / "b1" / "berry.yaml").read_text() == "new" and (dest / "b0" / "berry.yaml").read_text() == "keep"
    assert sorted(p.name for p in dest.iterdir()) == ["b0", "b1", "b1-000000.tar"]  # nothing left behind


def test_an_archive_reaching_outside_its_folder_is_refused(tmp_path):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        info = tarfile.TarInfo("../escaped.txt")
        info.size = 1
        tar.addfile(info, io.BytesIO(b"x"))
    with pytest.raises(tarfile.TarError):
        node_files.install(buf.getvalue(), tmp_path / "dest")
    assert not (tmp_path / "escaped.txt").exists()


def test_streamed_log_chunks_and_the_final_log_give_each_byte_once_in_order(tmp_path):
    """Mutant seen to fail: chunk() without the already-written check (duplicated lines)."""
    node_log, driver_log = tmp_path / "node.log", tmp_path / "driver.log"
    driver_log.write_text("earlier attempt\n")
    tail, asm = node_files.LogTail(node_log, max_chunk=5), node_files.LogAssembler()
    node_log.write_text("line one\n")
    chunks = [tail.read_new(), tail.read_new()]
    with open(node_log, "a") as f:
        f.write("line two\n")
    chunks.append(tail.read_new())
    asm.chunk("b0#1.0", driver_log, *chunks[1])  # out of order: after a gap, ignored
    for c in chunks + chunks[:1]:  # and a repeat
        asm.chunk("b0#1.0", driver_log, *c)
    asm.finish("b0#1.0", driver_log, node_log.read_bytes())
    asm.chunk("b0#1.0", driver_log, 0, b"late chunk")  # after the end: ignored
    assert driver_log.read_text() == "earlier attempt\nline one\nline two\n"
    asm.finish("b0#2.0", driver_log, b"", note="=== attempt lost ===")
    assert driver_log.read_text().endswith("line two\n=== attempt lost ===\n")
