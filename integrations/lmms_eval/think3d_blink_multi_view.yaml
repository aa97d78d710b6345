# BLINK Multi-view Reasoning from a local parquet file, for lmms-eval >= 0.7 (offline: no hub).
#   python -m lmms_eval --include_path integrations/lmms_eval --tasks think3d_blink_multi_view ...
# The file is BLINK's own val split of Multi-view_Reasoning (its idx, prompt, choices, answer and
# image_1..image_4 columns), at the path below relative to the folder lmms-eval runs in; the
# prompt, the answer extractor and the metric are lmms-eval's own BLINK task's (utils.py here
# imports them and only decodes the images a parquet file stores as bytes).
task: think3d_blink_multi_view
dataset_path: parquet
dataset_kwargs:
  data_files:
    val: data/blink/Multi-view_Reasoning/val.parquet
test_split: val
output_type: generate_until
doc_to_visual: !function utils.blink_doc_to_visual
doc_to_text: !function utils.blink_doc_to_text
doc_to_target: "answer"
process_results: !function utils.blink_process_results
metric_list:
  - metric: blink_acc
    aggregation: !function utils.blink_aggregate_results
    higher_is_better: true
lmms_eval_specific_kwargs:
  default:
    pre_prompt: "Note: You only need to respond with {} without providing any additional information.\n"
    post_prompt: ""
generation_kwargs:
  max_new_tokens: 1024
