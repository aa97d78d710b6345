"""Evaluation against a hostile world: malformed replies, kills, planted keys, hostile data."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from think3d.agent import Policy, SceneSource, Think3DAgent
from think3d.bench.report import build_table, tool_use
from think3d.bench.results import read_results
from think3d.bench.runner import run_eval
from think3d.bench.samples import Sample
from think3d.errors import InvalidInputError

from ..agent.conftest import make_model
from ..chat_server import ChatServer, raw, reply
from ..strategies import JSON_VALUES, fuzz
from .fixtures import png_bytes
from .test_eval_and_report import (
    eval_command,
    kill_after_results,
    responder,
    run_command,
    synthetic_results,
)


def hostile_responder(body):
    """Like ``responder``, but every question of a group ≡ 1 (mod 3) gets a truncated body."""
    question = json.dumps(body["messages"][1]["content"])
    group = int(re.search(r"group(\d+)", question).group(1))
    if group % 3 == 1:
        return raw('{"choices": [{"message": {"content": "<answ')
    return responder(body)


# Lines shaped like results, with any value in any field (ids collide with the good rows).
near_result = st.fixed_dictionaries(
    {
        "id": st.sampled_from(["among_1", "around_2", "x"]) | JSON_VALUES,
        "run": st.just(0) | JSON_VALUES,
    },
    optional={
        key: JSON_VALUES
        for key in ("benchmark", "category", "correct", "status", "views", "seconds", "tokens")
    },
)


def outcome(rows):
    return sorted((r.id, r.run, r.status, r.prediction, r.correct) for r in rows)


def test_malformed_replies_fail_their_samples_only_and_survive_a_kill(eval_env, tmp_path: Path):
    data, weights, env = eval_env
    with ChatServer(responder=hostile_responder, delay=0.15) as server:
        reference = run_command(eval_command(server, data, weights, tmp_path / "ref"), env)
        out = tmp_path / "killed"
        kill_after_results(eval_command(server, data, weights, out), env, out, 3)
        resumed = run_command(eval_command(server, data, weights, out), env)
    rows = read_results(tmp_path / "ref")
    failed = [r for r in rows if r.status == "model_error"]
    assert len(rows) == 8 and 0 < len(failed) < 8  # the others were evaluated
    assert all("not JSON" in r.error for r in failed)
    for run in (reference, resumed):
        # Non-zero, with a summary that counts the failures, on one line; no traceback.
        assert run.returncode == 2
        assert f"{len(failed)} of 8 results failed (model_error {len(failed)})" in run.stderr
        assert "Traceback" not in run.stderr + run.stdout
    assert outcome(read_results(out)) == outcome(rows)


def test_no_key_given_by_environment_flag_or_url_is_written_anywhere(eval_env, tmp_path: Path):
    data, weights, env = eval_env
    keys = {
        "environment": "sk-planted-env-7f3a9c",
        "flag": "sk-planted-flag-b81d2e",
        "url": "sk-planted-url-5c0e44",
    }
    env = {**env, "OPENAI_API_KEY": keys["environment"]}
    out = tmp_path / "run"
    with ChatServer(responder=hostile_responder) as server:
        url = server.base_url.replace("http://", f"http://user:{keys['url']}@")
        command = eval_command(server, data, weights, out, limit=4)
        command[command.index("--model") + 1] = f"openai:scripted@{url}"
        run = subprocess.run(
            [*command, "--api-key", keys["flag"]],
            env={**env, "THINK3D_CACHE_DIR": str(tmp_path / "cache")},
            capture_output=True,
            text=True,
            timeout=300,
        )
        # The key in the URL still authenticates (HTTP basic auth): it is used, not dropped.
        assert server.headers and "authorization" in {k.lower() for k in server.headers[0]}
    assert len(read_results(out)) == 4
    written = [p for p in [*out.rglob("*"), *(tmp_path / "cache").rglob("*")] if p.is_file()]
    assert any(p.name == "trajectory.json" for p in written)
    for key in keys.values():
        assert key not in run.stdout + run.stderr
        for path in written:
            assert key.encode() not in path.read_bytes(), f"{key} written to {path}"
    config = json.loads((out / "config.json").read_text())
    assert "***@127.0.0.1" in config["model"]


@pytest.mark.parametrize("ids", [["a/b", "a_b"], ["x", "x"]])
def test_ids_that_sanitise_alike_get_their_own_folders_and_duplicates_are_refused(
    ids, tmp_path: Path
):
    image = tmp_path / "image.png"
    image.write_bytes(png_bytes(1))
    samples = [
        Sample(
            id=sample_id,
            images=(str(image),),
            question="Left or right? A. left B. right",
            options={"A": "left", "B": "right"},
            answer="A",
            category="among",
            source={"benchmark": "mindcube"},
        )
        for sample_id in ids
    ]
    out = tmp_path / "run"
    with ChatServer(responder=lambda _body: reply("<answer>A</answer>")) as server:
        agent = Think3DAgent(make_model(server), policy=Policy("no-tools"))
        if len(set(ids)) < len(ids):
            with pytest.raises(InvalidInputError, match="unique"):
                run_eval(samples, agent, out, scene_for=no_scene)
            assert not (out / "results.jsonl").exists()
            return
        run_eval(samples, agent, out, scene_for=no_scene)
    folders = {r.id: r.trajectory for r in read_results(out)}
    assert set(folders) == set(ids) and len(set(folders.values())) == 2
    for sample_id, folder in folders.items():
        saved = json.loads((out / folder / "trajectory.json").read_text())
        assert saved["task"]["id"] == sample_id
        assert (out / folder).resolve().is_relative_to(out.resolve())


def no_scene(sample, images):
    return SceneSource.none()  # never asked: the policy uses no tools


@fuzz()
@given(lines=st.lists(JSON_VALUES | near_result, max_size=5))
def test_property_reports_read_only_well_formed_result_lines(lines, tmp_path_factory):
    folder = synthetic_results(tmp_path_factory.mktemp("run"), {0: {"among": 6, "around": 4}})
    with (folder / "results.jsonl").open("a") as handle:
        handle.writelines(json.dumps(line) + "\n" for line in lines)
        handle.write('{"id": "torn", "run": 0, "categ')
    good = read_results(folder)
    assert {r.id for r in good} >= {f"among_{k}" for k in range(3, 10)}  # untouched ids
    # What write_report computes from the lines (its heatmaps are tested elsewhere: slow here).
    table = build_table({"run": good}, "mindcube")
    assert 9 <= table.rows["run"]["Among"][2] <= 11
    assert tool_use(good)["renders_per_episode"] >= 0
