# Think3D-RL, the paper's settings (Qwen3-VL-4B-Instruct, GRPO, outcome-only reward).
model: Qwen/Qwen3-VL-4B-Instruct
data: runs/rl/train.jsonl          # from `think3d rl build-data`
output_dir: runs/rl/think3d
tools: true
max_renders: 3
render_size: 336
num_generations: 8
per_device_train_batch_size: 8
gradient_accumulation_steps: 4
learning_rate: 1.0e-6
lr_scheduler_type: cosine
warmup_ratio: 0.05
num_train_epochs: 1
max_completion_length: 1536        # tool results and their image tokens count towards it
loss_type: grpo
beta: 0.0                          # no KL term
format_weight: 1.0                 # lambda_fmt
zero_view_weight: 0.0              # the optional (0, 0) view penalty is off
freeze_vision: true
bf16: true
