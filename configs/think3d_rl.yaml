# Think3D-RL. Each value says where it comes from: the paper, the authors' training script
# (spagent@906c9b7 train/train_grpo.sh), the earlier supplement, or ours where all are silent.
model: Qwen/Qwen3-VL-4B-Instruct   # paper
data: runs/rl/train.jsonl          # from `think3d rl build-data` (977 MindCube_train items: paper)
output_dir: runs/rl/think3d
tools: true
max_renders: 3                     # paper: K = 3
render_size: 512                   # ours: the evaluation's render size (same inputs as eval)
view_preset: ours                  # ours: the evaluation default; `paper` for Eq. 3/4 literally
tool_set: think3d                  # paper: render_view alone (`spatial`: + the geometry tools, ours)
max_tool_calls: 8                  # ours: the evaluation's text-tool budget (used only with text tools)
num_generations: 8                 # paper: 8 rollouts per step
global_batch_size: 8               # paper: batch size 8 (completions over all GPUs; per-device derived)
gradient_accumulation_steps: 4     # paper
learning_rate: 1.0e-6              # paper
lr_scheduler_type: cosine          # paper
warmup_ratio: 0.05                 # paper
num_train_epochs: 1                # paper
max_turn_tokens: 1024              # paper: 1,024 tokens, per round as in the authors' code
# max_completion_length: derived   # ours: (K + 1) turns + K renders; set to override
temperature: 0.6                   # authors' script and earlier supplement
repetition_penalty: 1.1            # authors' script
loss_type: grpo                    # paper: GRPO
beta: 0.001                        # authors' script (the earlier supplement says 0.05)
epsilon: 0.2                       # earlier supplement (clip ε; also TRL's default)
max_grad_norm: 0.5                 # authors' script and earlier supplement
weight_decay: 0.1                  # earlier supplement (the script sets none)
format_weight: 1.0                 # paper: lambda_fmt = 1
zero_view_weight: 0.0              # ours: the optional (0, 0)-view penalty is off
freeze_vision: true                # paper: vision encoder frozen, LM fully fine-tuned
bf16: true
