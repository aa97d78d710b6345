"""Rewards as a table of completions; the data builder; the config."""

from __future__ import annotations

from pathlib import Path

import pytest

from think3d.bench.samples import Sample
from think3d.errors import InvalidInputError
from think3d.rl.config import RLConfig, load_config
from think3d.rl.data import build_training_set, missing_scenes, read_rows, write_rows
from think3d.rl.rewards import accuracy_reward, format_reward, total_reward, zero_view_penalty

CALL = (
    '<tool_call>{"name": "render_view", "arguments": {"camera": 1, "mode": "ego", '
    '"azimuth": 30, "elevation": 0}}</tool_call>'
)


@pytest.mark.parametrize(
    ("turns", "answer", "accuracy", "format_"),
    [
        ([CALL, "So it is <answer>B</answer>"], "B", 1.0, 1.0),
        (["<answer>B</answer>"], "B", 1.0, 1.0),  # answering at once is fine
        (["<answer>A</answer>"], "B", 0.0, 1.0),
        (["The answer is B."], "B", 0.0, 0.0),  # outside the tags
        (["<ANSWER>b</ANSWER>"], "B", 1.0, 1.0),  # lowercase tags and letter parse strictly
        (["<answer>A</answer> no, <answer>B</answer>"], "B", 0.0, 0.0),  # two answers
        (["I cannot tell."], "B", 0.0, 0.0),  # no answer
        (["<tool_call>{not json}</tool_call>", "<answer>B</answer>"], "B", 1.0, 0.0),
        (["thinking without a call", "<answer>B</answer>"], "B", 1.0, 0.0),
        ([CALL, CALL], "B", 0.0, 0.0),  # never answered
        ([], "B", 0.0, 0.0),
    ],
)
def test_reward_table(turns, answer, accuracy, format_):
    final = turns[-1] if turns else ""
    assert accuracy_reward(final, answer) == accuracy
    assert format_reward(turns) == format_
    assert total_reward(turns, answer) == accuracy + format_


def test_zero_view_penalty_is_off_by_default():
    views = [{"azimuth": 0.0, "elevation": 0.0}, {"azimuth": 45.0, "elevation": 0.0}]
    assert zero_view_penalty(views) == -1.0
    assert total_reward(["<answer>B</answer>"], "B", views=views) == 2.0
    assert total_reward(["<answer>B</answer>"], "B", views=views, zero_view_weight=0.5) == 1.5


def sample(item_id: str, scene: str) -> Sample:
    return Sample(
        id=item_id,
        images=(f"img/{scene}/1.png", f"img/{scene}/2.png"),
        question="q",
        options={"A": "", "B": ""},
        answer="A",
        category="among",
    )


def test_training_set_excludes_every_evaluation_scene_and_is_seeded():
    train = [sample(f"among_t{k}", f"scene{k % 40}") for k in range(200)]
    evaluation = [sample(f"among_e{k}", f"scene{k}") for k in range(10)]  # scenes 0..9
    chosen = build_training_set(train, evaluation, size=100, seed=3)
    assert chosen.excluded == 50 and chosen.pool == 200
    assert len(chosen.samples) == 100
    assert not any(int(s.images[0].split("scene")[1].split("/")[0]) < 10 for s in chosen.samples)
    again = build_training_set(list(reversed(train)), evaluation, size=100, seed=3)
    assert sorted(s.id for s in again.samples) == sorted(s.id for s in chosen.samples)
    other = build_training_set(train, evaluation, size=100, seed=4)
    assert {s.id for s in other.samples} != {s.id for s in chosen.samples}
    with pytest.raises(InvalidInputError, match="only 150"):
        build_training_set(train, evaluation, size=151)


def test_missing_cache_entries_are_reported(tmp_path: Path):
    present = tmp_path / "a.npz"
    present.write_bytes(b"x")
    samples = [sample("among_1", "s1"), sample("among_2", "s2")]
    rows = write_rows(
        tmp_path / "train.jsonl",
        samples,
        lambda s: str(present) if s.id == "among_1" else str(tmp_path / "no.npz"),
    )
    assert missing_scenes(rows) == ["among_2"]
    assert read_rows(tmp_path / "train.jsonl") == rows


def test_config_defaults_are_the_papers_and_unknown_keys_fail(tmp_path: Path):
    config = load_config(Path(__file__).parents[2] / "configs" / "think3d_rl.yaml")
    assert config == RLConfig()
    assert (
        config.num_generations,
        config.global_batch_size,
        config.gradient_accumulation_steps,
        config.learning_rate,
        config.max_turn_tokens,
    ) == (8, 8, 4, 1e-6, 1024)
    arguments = config.grpo_arguments()
    assert arguments["lr_scheduler_type"] == "cosine" and arguments["warmup_steps"] == 0.05
    assert arguments["loss_type"] == "grpo"
    # The authors' training script (spagent@906c9b7 train/train_grpo.sh) and the earlier
    # supplement: T 0.6, repetition penalty 1.1, KL 0.001 (supplement 0.05), grad norm 0.5.
    assert (
        arguments["temperature"],
        arguments["repetition_penalty"],
        arguments["beta"],
        arguments["max_grad_norm"],
        arguments["weight_decay"],
        arguments["epsilon"],
    ) == (0.6, 1.1, 0.001, 0.5, 0.1, 0.2)
    baseline = load_config(Path(__file__).parents[2] / "configs" / "standard_grpo.yaml")
    for name in ("temperature", "repetition_penalty", "beta", "max_grad_norm", "weight_decay"):
        assert getattr(baseline, name) == getattr(config, name)  # the same training, no tool
    assert baseline.tools is False
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: x\nlearning_rte: 1.0\n")
    with pytest.raises(InvalidInputError, match="learning_rte"):
        load_config(bad)
    with pytest.raises(InvalidInputError, match="multiple of num_generations"):
        RLConfig(num_generations=3, global_batch_size=8, gradient_accumulation_steps=1)
    old = tmp_path / "old.yaml"
    old.write_text("per_device_train_batch_size: 8\n")
    with pytest.raises(InvalidInputError, match="global_batch_size"):
        load_config(old)
    # Every default says its source; the two sources' disagreement on KL is stated.
    from think3d.rl.config import SOURCES

    assert SOURCES["beta"].startswith("authors' script") and "0.05" in SOURCES["beta"]
    assert SOURCES["weight_decay"].startswith("earlier supplement")
    text = (Path(__file__).parents[2] / "configs" / "think3d_rl.yaml").read_text()
    assert "beta: 0.001  " in text and "# authors' script (the earlier supplement says" in text
    for name in SOURCES.keys() - {"views", "max_completion_length"}:  # commented / renamed
        assert f"\n{name}:" in text, name


@pytest.mark.parametrize("processes", [1, 8])
def test_the_paper_batch_is_global_on_1_and_8_processes(processes):
    config = RLConfig()
    plan = config.batch_plan(processes, 977)
    assert plan.per_device_batch == 8 // processes
    # 8 completions per micro-step × 4 accumulation = 32 completions = 4 prompts of 8 rollouts.
    assert (plan.completions_per_step, plan.prompts_per_step) == (32, 4)
    assert plan.total_steps == 245  # ceil(977 / 4): the paper's ≈ 244 optimizer steps
    arguments = config.grpo_arguments(processes)
    assert arguments["per_device_train_batch_size"] * processes == 8
    assert "effective batch 32 completions = 4 prompts" in plan.describe()
    with pytest.raises(InvalidInputError, match="split"):
        config.batch_plan(3, 977)


def test_each_turn_has_the_papers_budget_and_the_rollout_fits_k_renders():
    config = RLConfig()
    arguments = config.grpo_arguments()
    assert arguments["generation_kwargs"]["max_new_tokens"] == 1024
    render = (512 // 32) ** 2 + 40
    assert arguments["max_completion_length"] == 4 * 1024 + 3 * render
    assert RLConfig(use_vllm=True).grpo_arguments()["generation_kwargs"] == {"max_tokens": 1024}
    assert RLConfig(tools=False).completion_budget == 1024


def test_build_data_command(tmp_path: Path):
    import json

    from ..bench.fixtures import mindcube_folder
    from ..test_cli import think3d

    root = mindcube_folder(tmp_path / "mc", per_setting=4)
    table = root / "data" / "raw" / "MindCube_tinybench.jsonl"
    items = [json.loads(line) for line in table.read_text().splitlines()]
    train = []
    for k, item in enumerate(items):  # a copy of every eval item (same scene) + a fresh scene
        train.append({**item, "id": f"among_shared{k}"})
        fresh = [
            path.replace("/among_", "/fresh_among_")
            .replace("/around", "/fresh_around")
            .replace("/rotation", "/fresh_rotation")
            .replace("/other", "/fresh_other")
            for path in item["images"]
        ]
        for old, new in zip(item["images"], fresh, strict=True):
            (root / "data" / new).parent.mkdir(parents=True, exist_ok=True)
            (root / "data" / new).write_bytes((root / "data" / old).read_bytes())
        train.append({**item, "id": f"among_fresh{k}", "images": fresh})
    (table.parent / "MindCube_train.jsonl").write_text("".join(json.dumps(t) + "\n" for t in train))
    result = think3d(
        "rl",
        "build-data",
        "--data-dir",
        str(root),
        "--out",
        str(tmp_path / "rl"),
        "--size",
        "5",
        "--no-reconstruct",
        "--backend",
        "colmap",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    rows = read_rows(tmp_path / "rl" / "train.jsonl")
    assert len(rows) == 5 and all(r["id"].startswith("among_fresh") for r in rows)
    assert f"{len(train) // 2} excluded" in result.stdout
    assert "5 scenes are not cached yet" in result.stdout
    ids = json.loads((tmp_path / "rl" / "train_ids.json").read_text())["ids"]
    assert ids == [r["id"] for r in rows]


def test_rl_prompts_are_the_evaluations_first_messages(tmp_path: Path):
    """A trained policy is evaluated on exactly the inputs it learned on."""
    from think3d.agent import Task
    from think3d.agent.episode import Episode
    from think3d.agent.loop import Think3DAgent
    from think3d.agent.protocols import build_messages
    from think3d.bench import load_benchmark
    from think3d.models.base import ImagePart, TextPart
    from think3d.rl.train import build_dataset

    from ..bench.fixtures import mindcube_folder

    sample = load_benchmark(
        "mindcube", "tiny", mindcube_folder(tmp_path / "mc"), work_dir=tmp_path
    )[0]
    rows = write_rows(tmp_path / "train.jsonl", [sample], lambda s: "scene.npz")
    config = RLConfig()
    record = build_dataset(read_rows(tmp_path / "train.jsonl"), config)[0]
    assert rows[0]["options_in_question"] is True

    class _NoModel:
        model_id = "none"

        def settings(self):
            return {}

    agent = Think3DAgent(_NoModel(), protocol="native", max_renders=config.max_renders)  # type: ignore[arg-type]
    task = Task.from_images(
        sample.load_images(),
        question=sample.question,
        options=sample.options,
        id=sample.id,
        options_in_question=sample.options_in_question,
    )
    episode = Episode(
        task=task,
        system_prompt=agent._system_prompt(task),
        policy="think3d",
        protocol="native",
        model_id="none",
        settings={},
    )
    system, user = build_messages(episode, "native")[:2]
    evaluation = [
        ("text", part.text) if isinstance(part, TextPart) else ("image",)
        for part in user.content
        if isinstance(part, TextPart | ImagePart)
    ]
    training = [
        ("text", part["text"]) if part["type"] == "text" else ("image",)
        for part in record["prompt"][1]["content"]
    ]
    assert training == evaluation
    assert record["prompt"][0]["content"][0]["text"] == system.content[0].text
    assert config.render_size == agent.render_size


def test_rl_views_reach_the_environment_and_its_schema():
    from think3d.rl.environment import environment_class

    config = RLConfig(view_preset="paper")
    assert config.tool().view_preset == "paper"
    env = environment_class(config.toolset())()
    assert env._tools.render.view_preset == "paper"
    assert "centroid" in type(env).render_view.__doc__
    assert "backs away" in environment_class(RLConfig().toolset()).render_view.__doc__
    with pytest.raises(InvalidInputError, match="view_preset"):
        RLConfig(view_preset="literal")
