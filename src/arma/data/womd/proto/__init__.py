"""WOMD protobuf messages: ``.proto`` sources and their committed protoc output (``*_pb2.py``).

Regenerate after editing a ``.proto``: ``python -m arma.data.womd.proto.compile``.
"""
