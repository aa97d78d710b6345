"""The RL environment is the agent's tool: same validation, messages, captions and budget."""

from __future__ import annotations

from think3d.agent.tools import validate_arguments
from think3d.rl.environment import Think3DEnv


def test_environment_renders_validates_and_keeps_the_budget(room, tmp_path):
    path = room.save(tmp_path / "room.npz")
    env = Think3DEnv(max_renders=2, render_size=64)
    assert env.reset(scene=str(path), answer="B") is None
    first = env.render_view(camera=2, mode="global", azimuth=45, elevation=30)
    assert first[0]["type"] == "image" and first[0]["image"].size == (64, 48)
    assert first[1]["text"] == "Render 1: camera 2, global, azimuth 45°, elevation 30°"
    wrong = env.render_view(camera=7, mode="ego", azimuth=0, elevation=0)
    expected = validate_arguments({"camera": 7, "mode": "ego", "azimuth": 0, "elevation": 0}, 4)
    assert wrong == expected.message  # the agent's own error text
    last = env.render_view(camera=1, mode="ego", azimuth=-30, elevation=10)
    assert "You have used all 2 renders" in last[1]["text"]
    refused = env.render_view(camera=1, mode="ego", azimuth=0, elevation=0)
    assert refused.startswith("Refused")
    assert [e["valid"] for e in env.log] == [True, False, True, False]
    env.reset(scene=str(path))
    assert env.log == [] and env.renders == 0


def test_the_tool_method_documents_the_senses_for_trl():
    doc = Think3DEnv.render_view.__doc__
    assert "azimuth > 0 turns right" in doc and "elevation > 0 from above" in doc
    assert "Args:" in doc and "camera:" in doc and "elevation:" in doc
    public = [
        n for n in dir(Think3DEnv) if not n.startswith("_") and callable(getattr(Think3DEnv, n))
    ]
    assert public == ["render_view", "reset"]  # TRL exposes every public method as a tool


def test_hostile_arguments_are_error_observations_with_a_bounded_echo(room, tmp_path):
    env = Think3DEnv(max_renders=2, render_size=64)
    env.reset(scene=str(room.save(tmp_path / "room.npz")))
    for arguments in (
        {"camera": 10**400, "mode": "global", "azimuth": 0, "elevation": 0},
        {"camera": 10**5000, "mode": "global", "azimuth": 0, "elevation": 0},
        {"camera": 1, "mode": "x" * 1_000_000, "azimuth": 0, "elevation": 0},
        {"camera": 1, "mode": "ego", "azimuth": 10**400, "elevation": float("nan")},
        {"camera": [1], "mode": None, "azimuth": {}, "elevation": "9" * 100_000},
    ):
        message = env.render_view(**arguments)
        assert isinstance(message, str) and message.startswith("Error:") and len(message) < 400
    assert env.renders == 0 and all(len(repr(e)) < 1000 for e in env.log)


def test_a_spatial_environment_exposes_each_tool_with_the_evaluations_results(room, tmp_path):
    from think3d.agent.toolset import PointBook, ToolSet
    from think3d.rl.config import RLConfig
    from think3d.rl.environment import environment_class
    from think3d.spatial import camera_pose

    config = RLConfig(tool_set="spatial", max_tool_calls=2)
    cls = environment_class(config.toolset(), config.max_tool_calls)
    public = [n for n in dir(cls) if not n.startswith("_") and callable(getattr(cls, n))]
    assert public == ["camera_pose", "locate", "measure", "render_view", "reset", "top_down_map"]
    assert "0 to 1000" in cls.locate.__doc__ and "Args:" in cls.locate.__doc__
    assert Think3DEnv.render_view.__doc__ == cls.render_view.__doc__  # one description
    # Only the listed tools: an ablation set has no render_view for TRL to find.
    ablated = environment_class(ToolSet.parse("camera_pose"))
    assert not hasattr(ablated, "render_view") and hasattr(ablated, "camera_pose")
    env = cls(max_renders=1, render_size=64)
    env.reset(scene=str(room.save(tmp_path / "room.npz")))
    pose = env.camera_pose(camera=2)
    assert pose == camera_pose(room, 2, 1).sentence()
    assert env.log[-1]["result"] == camera_pose(room, 2, 1).to_json()
    missed = env.locate(camera=1, x=500, y=2)  # background: an error observation
    assert missed.startswith("Error: locate: camera 1's image shows no surface")
    located = env.locate(camera=1, box=[400, 400, 600, 700], label="table")
    assert located.startswith("P1 (table) is ")
    # The text budget (2) is used up by the two valid calls; the image budget is separate.
    assert env.measure(a="camera 1", b="table").startswith("Refused: the budget of 2 geometry")
    drawn = env.top_down_map()
    assert drawn[0]["type"] == "image" and drawn[1]["text"].startswith(
        "Render 1: Top-down map: camera 1 looks"
    )
    assert "You have used all 1 render" in drawn[1]["text"]
    assert env.top_down_map().startswith("Refused: the render budget of 1")
    assert [e["valid"] for e in env.log] == [True, False, True, False, True, False]
    assert env.log[2]["result"]["point"] == "P1" and env.log[4]["result"]["orientation"]
    env.reset(scene=str(tmp_path / "room.npz"))
    assert env.log == [] and env._points == PointBook()
    # TRL's tool iterations: K renders + the text budget + one refused call; its tool lists
    # get the evaluation's schemas, one per tool.
    assert config.grpo_arguments(1)["max_tool_calling_iterations"] == 3 + 2 + 1
    from types import SimpleNamespace

    from think3d.rl.train import use_tool_schemas

    trainer = SimpleNamespace(_env_tools={})
    use_tool_schemas(trainer, config.toolset(), [4])
    assert trainer._env_tools["cameras-4"] == config.toolset().openai_schemas(4)


def test_the_code_environment_runs_cells_in_one_kernel_per_rollout(room, tmp_path):
    import inspect

    from think3d.agent.toolset import ToolSet
    from think3d.rl.environment import environment_class

    # The escape tests run the sandbox; this one the environment's path, anywhere.
    cls = environment_class(ToolSet.parse("code"), max_tool_calls=3, code_sandbox="none")
    assert str(inspect.signature(cls.run_python)).startswith("(self, code: str)")
    env = cls(max_renders=1, render_size=48)
    env.reset(scene=str(room.save(tmp_path / "room.npz")))
    assert env.run_python(code="x = 20\nx * 2") == "40"
    shown = env.run_python(
        code="show(render_view(camera=1, mode='global', azimuth=0, elevation=30)['image'], 'v')\nx"
    )
    assert shown[0]["type"] == "image" and shown[1]["text"].startswith("Render 1: shown by")
    assert shown[-1]["text"] == "20" and env.renders == 1
    assert env.log[-1]["shown"] == 1 and env.log[-1]["result"]["value"] == "20"
    kernel = env._session.kernel
    env.reset(scene=str(tmp_path / "room.npz"))
    assert kernel is not None and kernel._process is None  # the rollout's kernel ended
