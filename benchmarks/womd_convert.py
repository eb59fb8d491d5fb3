"""WOMD reader throughput: read + convert + validate vs. decoding the raw protos only, one core.

Writes N copies of a WOMD-sized synthetic scene (100 agents x 91 frames, 300 map
features of up to 133 points, per-frame signals) to a TFRecord file, then times in the
same run (a) framing + CRC + ``Scenario.FromString`` per record, (b) ``read_scenarios``
(that, plus conversion to Scene and ``Scene.validate``) and (c) (b) plus writing the
prepared shard (what ``prepare.py data=womd`` does per file).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from _record import write_record
from _timing import best_seconds

from arma.data.split import ShardWriter
from arma.data.womd import read_scenarios, write_scenarios
from arma.data.womd.fixtures import womd_scene
from arma.data.womd.proto import scenario_pb2
from arma.data.womd.tfrecord import read_records

TRAIN_SCENES = 487_000  # WOMD v1.2 training split, approximately


def decode_only(path: Path) -> int:
    return sum(1 for data in read_records(path) if scenario_pb2.Scenario.FromString(data))


def convert(path: Path) -> int:
    return sum(1 for _ in read_scenarios(path))


def convert_and_save(path: Path, shard: Path) -> int:
    writer = ShardWriter(shard)
    for scene in read_scenarios(path):
        writer.write(scene)
    writer.commit({})
    return len(writer.files)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--copies", type=int, default=100, help="scenes in the file")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    n = args.copies
    scene = womd_scene(0, num_agents=100, num_map_features=300, points_per_feature=133)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.tfrecord"
        write_scenarios(path, [scene] * n)
        record_mb = path.stat().st_size / 1e6 / n
        decode_s = best_seconds(lambda: decode_only(path), args.repeats)
        convert_s = best_seconds(lambda: convert(path), args.repeats)
        save_s = best_seconds(lambda: convert_and_save(path, Path(tmp) / "shard"), args.repeats)
    print(f"scene: {scene.num_agents} agents x {scene.num_steps} frames, {scene.num_map_features} map "
          f"features, {scene.map_points.shape[0]} map points, {scene.signal_lane_id.size} signal lanes, "
          f"{record_mb:.2f} MB per record; {n} records, best of {args.repeats}")
    for label, seconds in (("decode protos only", decode_s), ("read+convert+validate", convert_s),
                           ("... + write shard (.npz)", save_s)):
        print(f"{label:26s}: {n / seconds:7.1f} scenes/s per core ({1e3 * seconds / n:6.2f} ms/scene)")
    print(f"conversion overhead       : {convert_s / decode_s:7.2f}x the raw decode time")
    write_record("womd_convert", {"read+convert+validate (scenes/s per core)": n / convert_s,
                                  "+ write (scenes/s per core)": n / save_s,
                                  "vs raw decode": convert_s / decode_s})
    for cores in (1, 8, 16, 64):
        minutes = TRAIN_SCENES * save_s / n / cores / 60
        print(f"train split ({TRAIN_SCENES} scenes), {cores:2d} cores: {minutes:6.1f} min "
              "(read+convert+validate+write, CPU only)")


if __name__ == "__main__":
    main()
