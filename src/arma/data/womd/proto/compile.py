"""Regenerate the committed ``*_pb2.py`` from the ``.proto`` files with grpcio-tools' protoc.

``python -m arma.data.womd.proto.compile [--out DIR]``. Files are compiled relative to
``src/`` so the generated imports read ``from arma.data.womd.proto import map_pb2``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

PROTO_DIR = Path(__file__).resolve().parent
SRC_ROOT = PROTO_DIR.parents[3]
PROTOS = ("map.proto", "scenario.proto", "sim_agents_submission.proto")


def generated_name(proto: str) -> str:
    """``scenario.proto`` -> ``scenario_pb2.py``."""
    return proto.removesuffix(".proto") + "_pb2.py"


def compile_protos(out_root: str | Path = SRC_ROOT) -> list[Path]:
    """Run protoc on :data:`PROTOS`; returns the generated files (under ``out_root/arma/data/womd/proto``)."""
    from grpc_tools import protoc

    out_root = Path(out_root)
    out_dir = out_root / PROTO_DIR.relative_to(SRC_ROOT)
    out_dir.mkdir(parents=True, exist_ok=True)
    args = ["grpc_tools.protoc", f"--proto_path={SRC_ROOT}", f"--python_out={out_root}",
            *(str(PROTO_DIR / name) for name in PROTOS)]
    if protoc.main(args) != 0:
        raise RuntimeError(f"protoc failed on {', '.join(PROTOS)} (see its message above)")
    return [out_dir / generated_name(name) for name in PROTOS]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=SRC_ROOT, help="output root (default: the src/ folder)")
    for path in compile_protos(parser.parse_args(argv).out):
        print(path)


if __name__ == "__main__":
    main()
