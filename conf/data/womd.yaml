# Waymo Open Motion Dataset v1.2, Scenario protos in TFRecord files (plain or gzip):
#   python prepare.py data=womd data.raw_dir=/path/to/uncompressed/scenario
source: womd
name: womd
# Folder holding training/, validation/ and testing/ (required).
raw_dir: ???
# Files of each split, relative to raw_dir; one prepared shard per file.
splits:
  train:
    pattern: "training/training.tfrecord*"
  val:
    pattern: "validation/validation.tfrecord*"
  test:
    pattern: "testing/testing.tfrecord*"
# "i/n": this machine converts the files whose index in the sorted list is i modulo n.
shard: "0/1"
# raise: stop at the first bad record; skip: drop it and list it in summary.json.
on_error: raise
