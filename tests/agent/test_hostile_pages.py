"""`think3d show` on hostile trajectories: only the folder's own images are embedded, and any
document is a page or a one-line error."""

from __future__ import annotations

import json
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from think3d.errors import InvalidInputError
from think3d.viz.trajectory_page import trajectory_html

from ..bench.fixtures import png_bytes
from ..strategies import JSON_VALUES, fuzz
from ..test_cli import think3d


def trajectory(folder: Path, **fields) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    document = {
        "format": "think3d-trajectory-v1",
        "task": {"id": "q1", "question": "Which way?", "images": [], "options": {}},
        "model": {"id": "m"},
        "policy": "think3d",
        "protocol": "native",
        "status": "answered",
        "renders": 0,
        "steps": [],
        **fields,
    }
    (folder / "trajectory.json").write_text(json.dumps(document))
    return folder


def test_only_image_files_inside_the_trajectory_folder_are_embedded(tmp_path: Path):
    secret = tmp_path / "secret.png"
    secret.write_bytes(b"SECRET-BYTES" + png_bytes(1))
    folder = tmp_path / "run"
    (folder / "images").mkdir(parents=True)
    (folder / "images" / "input_1.png").write_bytes(png_bytes(2))
    (folder / "images" / "link.png").symlink_to(secret)
    (folder / "notes.txt").write_text("not an image")
    hostname = "/etc/hostname"
    references = [
        "images/input_1.png",
        hostname,
        "../secret.png",
        str(secret),
        "images/link.png",
        "notes.txt",
        7,
    ]
    trajectory(
        folder,
        task={"id": "q", "question": "?", "images": references},
        steps=[{"type": "observation", "valid": True, "text": "r", "image": str(secret)}],
    )
    result = think3d("show", str(folder), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    page = (folder / "trajectory.html").read_text()
    assert page.count("data:image/png;base64,") == 1  # images/input_1.png only
    import base64

    leaked = [base64.b64encode(secret.read_bytes()[:12]).decode()[:12]]
    if Path(hostname).is_file():
        leaked.append(base64.b64encode(Path(hostname).read_bytes()).decode()[:8])
    assert not any(text in page for text in leaked)
    assert page.count("not embedded") == len(references)  # 6 refused inputs + the render


def test_a_trajectory_without_a_task_is_a_one_line_error(tmp_path: Path):
    folder = trajectory(tmp_path / "run")
    document = json.loads((folder / "trajectory.json").read_text())
    del document["task"]
    (folder / "trajectory.json").write_text(json.dumps(document))
    result = think3d("show", str(folder), cwd=tmp_path)
    assert result.returncode == 2 and "has no task" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


step = st.fixed_dictionaries(
    {"type": st.sampled_from(["model", "observation", "user"]) | JSON_VALUES},
    optional={
        "text": JSON_VALUES,
        "valid": JSON_VALUES,
        "image": JSON_VALUES,
        "latency_s": JSON_VALUES,
        "usage": JSON_VALUES,
        "tool_calls": st.lists(st.dictionaries(st.sampled_from(["name", "arguments"]), JSON_VALUES))
        | JSON_VALUES,
    },
)
document = st.fixed_dictionaries(
    {"format": st.just("think3d-trajectory-v1")},
    optional={
        "task": st.fixed_dictionaries(
            {},
            optional={
                "id": JSON_VALUES,
                "question": JSON_VALUES,
                "images": JSON_VALUES,
                "options": JSON_VALUES,
            },
        )
        | JSON_VALUES,
        "steps": st.lists(step, max_size=4) | JSON_VALUES,
        "answer": JSON_VALUES,
        "seconds": st.dictionaries(st.text(max_size=5), JSON_VALUES) | JSON_VALUES,
        "usage": JSON_VALUES,
        "renders": JSON_VALUES,
        "error": JSON_VALUES,
    },
)


@fuzz(2)
@given(document=document | JSON_VALUES)
def test_property_any_trajectory_document_is_a_page_or_an_input_error(document, tmp_path):
    path = tmp_path / "trajectory.json"
    path.write_text(json.dumps(document))
    try:
        page = trajectory_html(path)
    except InvalidInputError as exc:
        assert "\n" not in str(exc)
    else:
        assert page.startswith("<!doctype html>") and "<script" not in page.lower()


def test_a_link_named_like_an_image_to_another_file_in_the_folder_is_a_page(tmp_path: Path):
    """The media type comes from the reference's name, as the page always did: a ``.png``
    link to a ``.txt`` inside the folder is embedded under the name it was given."""
    folder = tmp_path / "run"
    (folder / "images").mkdir(parents=True)
    (folder / "notes.txt").write_bytes(png_bytes(3))
    (folder / "images" / "input_1.png").symlink_to(folder / "notes.txt")
    trajectory(folder, task={"id": "q", "question": "?", "images": ["images/input_1.png"]})
    page = trajectory_html(folder)
    assert page.count("data:image/png;base64,") == 1
