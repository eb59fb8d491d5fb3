defaults:
  - cpu
accelerator: gpu
devices: 1
deterministic: false
precision: bf16-mixed
