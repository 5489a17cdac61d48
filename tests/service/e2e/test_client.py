"""locomotion.client (sync and async) and `locomotion remote transfer`, against a real server."""
from __future__ import annotations

import asyncio
import io
import json
import subprocess
import sys

import pytest

from locomotion.io.bvh import read_bvh, write_bvh
from locomotion.cli.main import main
from locomotion.core.ops import slice_motion
from locomotion.client import AsyncClient, Client, JobFailed, ProblemError
from locomotion.samples.synth import synth_walk

BROKEN = (b"HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition Wrotation\n}\n"
          b"MOTION\nFrames: 1\nFrame Time: 0.0333\n0 0 0\n")


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    folder = tmp_path_factory.mktemp("walks")
    paths = {}
    for style in ("basic", "tired", "jogging"):
        paths[style] = folder / f"{style}.bvh"
        paths[style].write_text(write_bvh(synth_walk(style, cycles=3, fps=30).motion))
    return paths


def _cli(*args: str, stdin: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "locomotion.cli.main", *args], input=stdin, capture_output=True,
                          timeout=300)


def test_sync_client_walks_the_whole_workflow(server, walks, tmp_path):
    with Client.create_session(server.url) as api:
        assert api.session()["clips"] == 0
        walk = api.upload(walks["basic"])                       # a path
        assert walk["name"] == "basic" and walk["analysis"]["cycle"] is not None
        tired = api.upload(walks["tired"].read_bytes(), name="tired")  # bytes
        with open(walks["jogging"], "rb") as handle:             # a binary file
            jog = api.upload(handle)
        assert jog["name"] == "jogging"
        assert [c["id"] for c in api.clips()] == [walk["id"], tired["id"], jog["id"]]

        seen: list[tuple[float, str]] = []
        job = api.submit_transfer(walk["id"], tired["id"], cycles=2)
        done = api.wait(job["id"], progress=lambda fraction, message: seen.append((fraction, message)))
        assert done["status"] == "succeeded" and seen[-1][0] == 1.0
        assert all(0.0 <= f <= 1.0 for f, _ in seen)
        data = api.result(job["id"])
        target = api.result(job["id"], to=tmp_path / "out.bvh")
        assert target.read_bytes() == data and read_bvh(data).frame_count > 0
        assert api.report(job["id"])["cycles"] == 2
        blend = api.submit_transfer(walk["id"], [(tired["id"], 0.7), (jog["id"], 0.3)])
        assert api.wait(blend["id"])["status"] == "succeeded"
        assert [j["id"] for j in api.jobs()] == [job["id"], blend["id"]]

        # Resuming the session from its id and token sees the same library.
        with Client(server.url, api.session_id, api.token) as again:
            assert [c["id"] for c in again.clips()] == [c["id"] for c in api.clips()]
        api.delete_session()
        with pytest.raises(ProblemError) as gone:
            api.session()
        assert gone.value.status == 401


def test_problems_become_exceptions_with_status_type_detail_and_line(server, walks):
    with Client.create_session(server.url) as api:
        with pytest.raises(ProblemError) as broken:
            api.upload(BROKEN, name="broken")
        error = broken.value
        assert (error.status, error.type, error.name, error.line) == (422, "/problems/invalid-bvh", "invalid-bvh", 5)
        assert "unknown channel 'Wrotation'" in error.detail and "line 5" in str(error)
        with pytest.raises(ProblemError) as missing:
            api.submit_transfer("c_0000000000000000", "c_0000000000000000")
        assert missing.value.status == 404 and missing.value.type == "/problems/not-found"
        walk_clip = api.upload(walks["basic"])
        walk = walk_clip["id"]
        one_cycle = synth_walk("basic", cycles=1, fps=30).motion
        short = api.upload(write_bvh(slice_motion(one_cycle, 0, int(one_cycle.frame_count * 0.7))).encode(), "short")
        with pytest.raises(ProblemError) as no_cycle:  # 70% of a gait cycle: no loop cycle, known at submit
            api.submit({"kind": "cycle", "input": short["id"], "repeat": 2})
        assert no_cycle.value.status == 422 and "a loop cycle needs SS of one foot" in no_cycle.value.detail
        # The last stance has no later stance of its foot: only the cycle search in the worker finds that out.
        job = api.submit({"kind": "cycle", "input": walk, "start_stance": len(walk_clip["analysis"]["stances"]) - 1})
        with pytest.raises(JobFailed) as failed:
            api.wait(job["id"])
        assert failed.value.job["status"] == "failed" and failed.value.job["error"]
        with pytest.raises(ProblemError) as invalid:
            api.submit({"kind": "cycle", "input": walk, "repeat": 0})
        assert invalid.value.status == 422 and invalid.value.errors[0]["loc"][-1] == "repeat"
        api.delete_session()


def test_async_client_runs_a_transfer(server, walks):
    async def scenario() -> tuple[bytes, list[float]]:
        api = await AsyncClient.create_session(server.url)
        async with api:
            walk, tired = await asyncio.gather(api.upload(walks["basic"]), api.upload(io.BytesIO(
                walks["tired"].read_bytes()), name="tired"))
            job = await api.submit_transfer(walk["id"], tired["id"])
            fractions: list[float] = []
            await api.wait(job["id"], progress=lambda fraction, message: fractions.append(fraction), poll=0.05)
            data = await api.result(job["id"])
            with pytest.raises(ProblemError) as problem:
                await api.upload(BROKEN, name="broken")
            assert problem.value.line == 5
            await api.delete_session()
            return data, fractions

    data, fractions = asyncio.run(scenario())
    assert read_bvh(data).frame_count > 0 and fractions[-1] == 1.0


def test_remote_transfer_gives_what_the_local_transfer_gives(server, walks, tmp_path, capsys):
    common = ["--input", str(walks["basic"]), "--timing", str(walks["tired"]), "--cycles", "2", "--no-scale"]
    assert main(["transfer", *common, "-o", str(tmp_path / "local.bvh"), "-q"]) == 0
    remote = _cli("remote", "transfer", "--server", server.url, *common, "-o", str(tmp_path / "remote.bvh"),
                  "--report", str(tmp_path / "remote.json"))
    assert remote.returncode == 0, remote.stderr
    assert b"transfer [" in remote.stderr  # the progress bar
    assert (tmp_path / "remote.bvh").read_bytes() == (tmp_path / "local.bvh").read_bytes()
    assert json.loads((tmp_path / "remote.json").read_text())["cycles"] == 2
    capsys.readouterr()
    assert main(["remote", "transfer", "--server", server.url, *common, "-o", str(tmp_path / "remote.bvh")]) == 1
    assert "--force" in capsys.readouterr().err
    piped = _cli("remote", "transfer", "--server", server.url, "--input", "-", "--timing", str(walks["tired"]),
                 "--cycles", "2", "--no-scale", "-o", "-", "-q", stdin=walks["basic"].read_bytes())
    assert piped.returncode == 0 and piped.stderr == b""
    assert piped.stdout == (tmp_path / "local.bvh").read_bytes()


def test_remote_transfer_in_a_kept_session_with_clip_ids(server, walks, tmp_path, capsys):
    with Client.create_session(server.url) as api:
        tired = api.upload(walks["tired"])["id"]
        assert main(["remote", "transfer", "--server", server.url, "--session", api.session_id, f"--token={api.token}",
                     "--input", str(walks["basic"]), "--timing", f"{tired}:1", "-o", str(tmp_path / "out.bvh")]) == 0
        assert len(api.clips()) == 2 and len(api.jobs()) == 1  # the session is kept, with the uploaded input
        broken = tmp_path / "broken.bvh"
        broken.write_bytes(BROKEN)
        capsys.readouterr()
        assert main(["remote", "transfer", "--server", server.url, "--session", api.session_id,
                     f"--token={api.token}", "--input", str(broken), "--timing", tired, "-o", str(tmp_path / "x.bvh")]) == 1
        err = capsys.readouterr().err
        assert "422" in err and "(line 5)" in err and "Traceback" not in err
        assert main(["remote", "transfer", "--server", server.url, "--session", api.session_id, "--input",
                     str(walks["basic"]), "--timing", tired, "-o", str(tmp_path / "y.bvh")]) == 1
        assert "give both --session and --token" in capsys.readouterr().err
        api.delete_session()
    assert main(["remote", "transfer", "--server", "http://127.0.0.1:9", "--input", str(walks["basic"]),
                 "--timing", str(walks["tired"]), "-o", str(tmp_path / "z.bvh")]) == 1
    assert "cannot reach the server" in capsys.readouterr().err
