# Mine the benchmark list from a split (labeler rules; SUMO ground truth confirms). Deterministic.
name: decision_list
split: val
list: ${paths.root_dir}/lists/decision-${data.name}-${eval.split}-v1.json
max_per_class: 150
