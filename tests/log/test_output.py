"""claim_output: exclusive create, --force, a lock held across processes, timestamped names."""

from __future__ import annotations

import datetime as dt
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from sanav_replay.errors import OutputBusyError, OutputExistsError, UsageError
from sanav_replay.log.output import claim_output, file_size_text, refuse_existing, timestamped_path
from tests.log.conftest import subprocess_env


def test_a_new_path_appears_only_when_complete_and_an_existing_one_is_kept(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    with claim_output(out) as claim:
        assert claim.created and not out.exists() and claim.partial.parent == tmp_path
        with open(claim.partial, "wb") as f:
            f.write(b"first run")
    assert out.read_bytes() == b"first run" and sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]
    with pytest.raises(OutputExistsError, match=r"already exists and was kept.*--force"):
        claim_output(out)
    with pytest.raises(OutputExistsError, match="--overwrite"):
        refuse_existing(out, force=False, flag="--overwrite")
    assert out.read_bytes() == b"first run"


def test_force_replaces_at_the_end(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"old")
    with claim_output(out, force=True) as claim:
        assert not claim.created and out.read_bytes() == b"old"
        claim.partial.write_bytes(b"new")
    assert out.read_bytes() == b"new"


def test_in_place_writes_the_output_itself(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    with claim_output(out, in_place=True) as claim:
        assert claim.partial == out and out.exists()
        out.write_bytes(b"recorded")
    assert out.read_bytes() == b"recorded"


def test_a_failed_run_leaves_no_empty_file_behind(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    with pytest.raises(RuntimeError), claim_output(out):
        raise RuntimeError("the source did not open")
    assert not out.exists()
    out.write_bytes(b"kept")
    with pytest.raises(RuntimeError), claim_output(out, force=True) as claim:
        claim.partial.write_bytes(b"half")
        raise RuntimeError("the source died")
    assert out.read_bytes() == b"kept"  # replaced only by a complete run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_a_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="is a directory"):
        claim_output(tmp_path)


def test_a_path_locked_by_another_process_is_refused_even_with_force(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys
            from sanav_replay.log.output import claim_output
            with claim_output({str(out)!r}):
                print("claimed", flush=True)
                sys.stdin.read()  # hold the claim until the test closes stdin
        """)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=subprocess_env())
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "claimed"
        for force in (False, True):
            with pytest.raises(OutputBusyError, match="being written by another running sanav process"):
                claim_output(out, force=force)
            with pytest.raises(OutputBusyError):
                refuse_existing(out, force=force)
    finally:
        assert holder.stdin is not None
        holder.stdin.close()
        holder.wait(timeout=60)
    with claim_output(out, force=True):  # released when the holder ended
        pass


def test_timestamped_names_do_not_collide(tmp_path: Path) -> None:
    now = dt.datetime(2026, 12, 15, 15, 40, 51)
    first = timestamped_path(tmp_path, now=now)
    assert first.name == "sanav_2026_12_15-15_40_51.mcap"
    first.write_bytes(b"x")
    assert timestamped_path(tmp_path, now=now).name == "sanav_2026_12_15-15_40_51-2.mcap"


def test_file_size_text_is_the_size_on_disk(tmp_path: Path) -> None:
    small, big = tmp_path / "a", tmp_path / "b"
    small.write_bytes(bytes(812_400))
    big.write_bytes(bytes(11_700_000))
    assert (file_size_text(small), file_size_text(big)) == ("812.4 KB", "11.70 MB")
