# python tables.py [profile=cpu|demo|tiny|gpu] [root=<any folder of evaluate.py runs>] [dataset=<data name>]
# Reads only run artefacts (evaluate.py run directories, the train.py runs their checkpoints came from, wandb
# offline runs) and writes <out>/tables.md, tables.tex, tables.json; prints the Markdown.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - profile: cpu

task_name: tables
root: ${paths.log_dir}/paper/${profile.name}     # searched recursively
dataset: ${profile.data}                         # the runs of this dataset (data.name)
out: ${root}/tables
tables: [table1, table2, table3, table4, control]
caption: null                                    # a line printed under the title of tables.md (what the runs are)
