# Paths are relative to the project root (ARMA_ROOT, else the launch directory).
root_dir: ${oc.env:ARMA_ROOT,${hydra:runtime.cwd}}
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/outputs
output_dir: ${hydra:runtime.output_dir}
