# The "standard GRPO" baseline: same data and schedule, no tool.
model: Qwen/Qwen3-VL-4B-Instruct
data: runs/rl/train.jsonl
output_dir: runs/rl/standard_grpo
tools: false
num_generations: 8
per_device_train_batch_size: 8
gradient_accumulation_steps: 4
learning_rate: 1.0e-6
lr_scheduler_type: cosine
warmup_ratio: 0.05
num_train_epochs: 1
max_completion_length: 1024
loss_type: grpo
beta: 0.0
format_weight: 1.0
freeze_vision: true
bf16: true
