#!/usr/bin/env bash
# The project's tasks, on a fresh machine with only Python ≥ 3.11 and pip:
#   bash dev.sh demo    build the demo scene and render views of it into out/
#   bash dev.sh test    lint (ruff), type-check (mypy) and run the test suite (what CI runs)
#   bash dev.sh bench   run the performance benchmarks
# Each task creates or updates the virtual environment in .venv first.
set -euo pipefail
cd "$(dirname "$0")"

PYTHON="${PYTHON:-python3}"
VENV="${VENV:-.venv}"

ensure_env() {
    local stamp="$VENV/.think3d-installed"
    local want
    want="$(cat pyproject.toml | "$PYTHON" -c 'import hashlib,sys; print(hashlib.sha256(sys.stdin.buffer.read()).hexdigest())')"
    if [[ -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
        return
    fi
    echo "==> creating the environment in $VENV" >&2
    "$PYTHON" -m venv "$VENV"
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
    "$VENV/bin/python" -m pip install --quiet -e ".[dev,recon,agent,local,bench,rl,serve,viewer]"
    # Compile the numba render kernels once (cached on disk): later processes start fast.
    "$VENV/bin/think3d" warmup
    echo "$want" > "$stamp"
}

# One thread for BLAS/OpenMP: on two shared cores, more threads make everything slower.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
export MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}" NUMBA_NUM_THREADS="${NUMBA_NUM_THREADS:-1}"

task="${1:-}"
shift || true
case "$task" in
    demo)
        ensure_env
        mkdir -p out
        "$VENV/bin/think3d" demo-scene -o out/demo.npz --images out/demo_images
        "$VENV/bin/think3d" render out/demo.npz --camera 2 --mode global --azimuth 45 \
            --elevation 30 -o out/global_cam2_az45_el30.png
        "$VENV/bin/think3d" render out/demo.npz --camera 1 --mode ego --azimuth 60 \
            -o out/ego_cam1_az60.png
        "$VENV/bin/think3d" views out/demo.npz -o out/views.png
        # With a model configured (e.g. THINK3D_MODEL=openai:gpt-4.1 and OPENAI_API_KEY, or
        # openai:Qwen/Qwen3-VL-4B-Instruct@http://localhost:8000/v1), ask about the room.
        if [[ -n "${THINK3D_MODEL:-}" ]]; then
            "$VENV/bin/think3d" ask out/demo_images/image_{1,2,3,4}.png --scene out/demo.npz \
                --question "Is the red cube to the left or to the right of camera 1?" \
                --option left --option right --model "$THINK3D_MODEL" --out out/ask
        else
            echo "set THINK3D_MODEL to also run 'think3d ask' on the demo room (see README)"
        fi
        ;;
    test)
        ensure_env
        "$VENV/bin/ruff" check src tests bench
        "$VENV/bin/mypy"
        set +e
        "$VENV/bin/python" -m pytest "$@"
        status=$?
        set -e
        if [[ $status -eq 5 ]]; then
            echo "error: pytest collected no tests" >&2
            exit 1
        fi
        exit $status
        ;;
    bench)
        ensure_env
        for script in bench/[!_]*.py; do
            echo "==> $script"
            "$VENV/bin/python" "$script" "$@"
        done
        ;;
    *)
        echo "usage: bash dev.sh demo|test|bench [args...]" >&2
        exit 2
        ;;
esac
