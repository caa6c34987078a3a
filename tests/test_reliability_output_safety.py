"""Issue 14, output safety: `-o` never destroys anything.

It never writes onto an input of the same run (same inode: the same path, another
spelling, a hard link, a symbolic link; a file inside a ROS 2 bag directory); it never
replaces anything but a regular file or a missing path (a character device, a FIFO and
/dev/stdout get the output written through them, a symbolic link is followed to its target
and stays a link); a legal 255-byte file name works and a longer one is a clear error.
Every case runs in a temporary directory and checks that the inputs are byte-identical
afterwards and that nothing else appeared.
"""

from __future__ import annotations

import os
import stat
import subprocess
import threading
from pathlib import Path

import pytest
from reliability_common import (
    CONSOLE_SCRIPT,
    assert_clean_error,
    assert_cli_error,
    run_cli,
)

from axxb_cli.errors import AxxbError
from axxb_cli.io.writers import check_output_not_input, resolve_output, write_atomic


@pytest.fixture()
def sim(tmp_path: Path) -> Path:
    out = tmp_path / "sim"
    done = run_cli("simulate", "--seed", "14", "--n", "12", "--out", out)
    assert done.exit_code == 0, done.stderr
    return out


def snapshot(directory: Path) -> dict[str, bytes]:
    """Every regular file under ``directory`` with its bytes (links and FIFOs by kind)."""
    files: dict[str, bytes] = {}
    for path in sorted(directory.rglob("*")):
        mode = path.lstat().st_mode
        if stat.S_ISLNK(mode):
            files[str(path)] = b"link -> " + os.fsencode(os.readlink(path))
        elif stat.S_ISREG(mode):
            files[str(path)] = path.read_bytes()
        else:
            files[str(path)] = f"mode {stat.S_IFMT(mode):o}".encode()
    return files


# --------------------------------------------------------------------------- inputs


def test_export_onto_its_own_input_is_refused(sim: Path) -> None:
    source = sim / "A.csv"
    before = snapshot(sim)
    result = run_cli("export", source, "-o", source)
    assert_cli_error(result, 1, str(source), "same file as the input FILE", "another file")
    assert snapshot(sim) == before


def test_export_onto_an_input_through_another_spelling_a_link_and_a_hard_link(
    sim: Path, tmp_path: Path
) -> None:
    source = sim / "A.csv"
    hard = tmp_path / "hard.csv"
    os.link(source, hard)
    soft = tmp_path / "soft.csv"
    soft.symlink_to(source)
    spelled = sim / ".." / "sim" / "." / "A.csv"
    before = snapshot(tmp_path)
    for target in (hard, soft, spelled):
        result = run_cli("export", source, "-o", target)
        assert_cli_error(result, 1, "same file as the input FILE")
    assert snapshot(tmp_path) == before


def test_simulate_onto_its_own_x_file_is_refused(sim: Path) -> None:
    before = snapshot(sim)
    result = run_cli("simulate", "--seed", "1", "--x", sim / "truth.yaml", "--out", sim)
    assert_cli_error(result, 1, "same file as --x", "another file")
    assert snapshot(sim) == before


def test_check_output_not_input_for_solve_and_compare(sim: Path, tmp_path: Path) -> None:
    """The helper solve and compare call: A, B and --truth, by inode."""
    inputs = [("A", sim / "A.csv"), ("B", sim / "B.csv"), ("--truth", sim / "truth.yaml")]
    for what, path in inputs:
        with pytest.raises(AxxbError, match=f"same file as {what} "):
            check_output_not_input(path, inputs)
    link = tmp_path / "X.yaml"
    link.symlink_to(sim / "truth.yaml")
    with pytest.raises(AxxbError, match="same file as --truth"):
        check_output_not_input(link, inputs)
    check_output_not_input(tmp_path / "new.yaml", inputs)  # a new file: fine
    check_output_not_input("-", inputs)
    check_output_not_input(None, inputs)
    check_output_not_input("/dev/null", inputs)


def test_an_output_inside_a_bag_directory_input_is_refused(tmp_path: Path) -> None:
    bag = tmp_path / "rosbag2_run"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    with pytest.raises(AxxbError, match="inside A"):
        check_output_not_input(bag / "metadata.yaml", [("A", bag)])
    check_output_not_input(tmp_path / "X.yaml", [("A", bag)])


def test_solve_onto_an_input_is_refused(sim: Path) -> None:
    before = snapshot(sim)
    a, b, truth = sim / "A.csv", sim / "B.csv", sim / "truth.yaml"
    for target, what in ((truth, "--truth"), (a, "A"), (b, "B")):
        result = run_cli("solve", a, b, "--truth", truth, "-o", target, "--format", "yaml")
        assert_cli_error(result, 1, f"same file as {what} ")
    assert snapshot(sim) == before


# --------------------------------------------------------------------------- not a file


def test_dev_null_stays_a_character_device(sim: Path) -> None:
    result = run_cli("solve", sim / "A.csv", sim / "B.csv", "-o", "/dev/null")
    assert result.exit_code == 0, result.stderr
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)
    assert result.stdout == ""


def test_a_device_node_is_written_through_not_replaced(sim: Path, tmp_path: Path) -> None:
    """A character device made with mknod (root in CI): the node stays a device."""
    node = tmp_path / "devices" / "null"
    node.parent.mkdir()
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # the null device
    except (PermissionError, AttributeError, OSError) as err:
        pytest.skip(f"cannot make a device node here: {err}")
    result = run_cli("solve", sim / "A.csv", sim / "B.csv", "-o", node)
    assert result.exit_code == 0, result.stderr
    assert stat.S_ISCHR(node.lstat().st_mode)
    assert os.major(node.lstat().st_rdev) == 1 and os.minor(node.lstat().st_rdev) == 3
    assert sorted(p.name for p in node.parent.iterdir()) == ["null"]


def test_a_fifo_gets_the_output_and_stays_a_fifo(sim: Path, tmp_path: Path) -> None:
    fifo = tmp_path / "out" / "pipe"
    fifo.parent.mkdir()
    os.mkfifo(fifo)
    received: list[bytes] = []

    def reader() -> None:
        with open(fifo, "rb") as handle:
            received.append(handle.read())

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    result = run_cli("solve", sim / "A.csv", sim / "B.csv", "-o", fifo)
    thread.join(timeout=30)
    assert result.exit_code == 0, result.stderr
    assert stat.S_ISFIFO(fifo.lstat().st_mode)
    expected = run_cli("solve", sim / "A.csv", sim / "B.csv")
    assert received == [expected.stdout.encode()]
    assert sorted(p.name for p in fifo.parent.iterdir()) == ["pipe"]


def test_a_symbolic_link_is_followed_and_stays_a_link(sim: Path, tmp_path: Path) -> None:
    results = tmp_path / "results"
    results.mkdir()
    target = results / "X_latest.yaml"
    target.write_text("old: result\n")
    link = tmp_path / "X.yaml"
    link.symlink_to(target)
    result = run_cli("solve", sim / "A.csv", sim / "B.csv", "-o", link)
    assert result.exit_code == 0, result.stderr
    assert link.is_symlink() and os.readlink(link) == str(target)
    expected = run_cli("solve", sim / "A.csv", sim / "B.csv")
    assert target.read_text() == expected.stdout
    assert sorted(p.name for p in results.iterdir()) == ["X_latest.yaml"]  # no temp file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X.yaml", "results", "sim"]


def test_a_dangling_symbolic_link_creates_its_target(tmp_path: Path) -> None:
    link = tmp_path / "X.yaml"
    link.symlink_to(tmp_path / "made.yaml")
    written = write_atomic(link, "a: 1\n")
    assert written == tmp_path / "made.yaml"
    assert link.is_symlink() and (tmp_path / "made.yaml").read_text() == "a: 1\n"


def test_dev_stdout_is_the_processes_stdout(sim: Path, tmp_path: Path) -> None:
    """`-o /dev/stdout` through the console script: into a pipe and into a file."""
    args = [str(CONSOLE_SCRIPT), "solve", str(sim / "A.csv"), str(sim / "B.csv")]
    expected = subprocess.run(args, capture_output=True, text=True, timeout=120)
    piped = subprocess.run([*args, "-o", "/dev/stdout"], capture_output=True, text=True)
    assert piped.returncode == 0, piped.stderr
    assert piped.stdout == expected.stdout
    into = tmp_path / "redirected.yaml"
    with into.open("wb") as handle:
        done = subprocess.run([*args, "-o", "/dev/stdout"], stdout=handle, stderr=subprocess.PIPE)
    assert done.returncode == 0, done.stderr
    assert into.read_text() == expected.stdout
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_block_devices_and_sockets_are_refused(tmp_path: Path) -> None:
    import socket

    path = tmp_path / "sock"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        server.bind(str(path))
        with pytest.raises(AxxbError, match="is a socket"):
            write_atomic(path, "x")
        assert stat.S_ISSOCK(path.lstat().st_mode)
    finally:
        server.close()


def test_resolve_output_kinds(tmp_path: Path) -> None:
    assert resolve_output("/dev/stdout").kind == "fd"
    assert resolve_output("/dev/stdout").fd == 1
    assert resolve_output("/dev/fd/2").fd == 2
    assert resolve_output("/dev/null").kind == "through"
    assert resolve_output(tmp_path / "new.yaml").kind == "file"
    with pytest.raises(AxxbError, match="is a directory"):
        resolve_output(tmp_path)


# --------------------------------------------------------------------------- names


def test_a_255_byte_file_name_works(sim: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    name = "X" * 250 + ".yaml"
    assert len(name) == 255
    result = run_cli("solve", sim / "A.csv", sim / "B.csv", "-o", out / name)
    assert result.exit_code == 0, result.stderr
    assert sorted(p.name for p in out.iterdir()) == [name]
    assert (out / name).read_text().startswith("method: batch")


def test_a_255_byte_file_name_in_utf8_works(tmp_path: Path) -> None:
    name = "é" * 125 + ".yaml"  # 2 bytes per é: 255 bytes
    assert len(name.encode()) == 255
    write_atomic(tmp_path / name, "a: 1\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_a_longer_file_name_is_a_clear_error(sim: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    target = out / ("X" * 251 + ".yaml")
    result = run_cli("solve", sim / "A.csv", sim / "B.csv", "-o", target)
    assert_cli_error(result, 1, "the file name is 256 bytes long", "at most 255")
    assert list(out.iterdir()) == []


def test_a_too_long_name_through_the_console_script(sim: Path, tmp_path: Path) -> None:
    target = tmp_path / ("Y" * 300 + ".json")
    done = subprocess.run(
        [str(CONSOLE_SCRIPT), "solve", str(sim / "A.csv"), str(sim / "B.csv"), "-o", str(target)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_clean_error(
        1, done.returncode, done.stderr, "file name is 305 bytes", stdout=done.stdout
    )
