"""How predictable the next control token is from the agent's own past, on the default data: count-based
predictors fitted on train tokens, scored on val beside the trivial baselines and (optionally) a trained model.

The predictors take the most frequent next token given a context counted over train: the previous token; the two
previous tokens; the previous token with the agent type and its speed (1 m/s bins). Each backs off to the shorter
context, then to the most frequent token, where train never saw its context. Scored like the trivial baselines:
val frames with a token and a previous one, overall and by agent type × moving (speed >= 0.3 m/s) / stopped.
Run: `python benchmarks/token_predictability.py [--train N] [--val N] [--ckpt last.ckpt]` after `make data`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from arma.data.codes import AgentType
from arma.models.checkpoint import load_trained
from arma.training.collate import collate_samples
from arma.training.dataset import CacheDataset

ROOT = Path(__file__).resolve().parents[1]
STOPPED = 0.3  # m/s, the labeler's stationary speed
SPEED_BINS = 40  # 1 m/s bins of the speed context; faster agents share the last
NONE = -1


def previous(tokens: np.ndarray, k: int) -> np.ndarray:
    """tokens [N, T] -> the token k frames before each frame [N, T] (NONE before the window)."""
    return np.concatenate((np.full_like(tokens[:, :k], NONE), tokens[:, :-k]), axis=1)


def scored(tokens: np.ndarray) -> np.ndarray:
    """[N, T] bool: frames with a token and a previous one (the trivial baselines' rows)."""
    return (tokens >= 0) & (previous(tokens, 1) >= 0)


def frames(samples: list[dict]) -> dict[str, np.ndarray]:
    """Scored (agent, frame) rows of every sample: target, previous two tokens, agent type, speed bin, moving."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("target", "prev", "prev2", "type", "speed", "moving")}
    for s in samples:
        tokens = s["tokens"].astype(np.int64)  # [N, T]
        speed = np.nan_to_num(s["recon_state"][..., 3].astype(np.float64))  # [N, T] at frame t
        rows = scored(tokens)
        kind = np.broadcast_to(s["agent_type"].astype(np.int64)[:, None], tokens.shape)
        for key, value in (("target", tokens), ("prev", previous(tokens, 1)), ("prev2", previous(tokens, 2)),
                           ("type", kind), ("speed", np.clip(speed, 0, SPEED_BINS - 1).astype(np.int64)),
                           ("moving", speed >= STOPPED)):
            cols[key].append(value[rows])
    return {k: np.concatenate(v) for k, v in cols.items()}


class CountPredictor:
    """Most frequent next token per context key (contexts unseen in fitting get ``fallback``)."""

    def __init__(self, keys: np.ndarray, targets: np.ndarray, vocab: int) -> None:
        pair, counts = np.unique(keys * vocab + targets, return_counts=True)
        key, target = pair // vocab, pair % vocab
        order = np.lexsort((-counts, key))  # per key, the most frequent target first
        first = np.ones(order.size, bool)
        first[1:] = key[order][1:] != key[order][:-1]
        self.keys, self.best = key[order][first], target[order][first]

    def predict(self, keys: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        at = np.clip(np.searchsorted(self.keys, keys), 0, self.keys.size - 1)
        return np.where(self.keys[at] == keys, self.best[at], fallback)


def context_keys(f: dict[str, np.ndarray], vocab: int) -> dict[str, np.ndarray]:
    v = vocab + 1  # NONE -> index vocab
    prev, prev2 = f["prev"] % v, f["prev2"] % v
    return {"previous token": prev, "two previous tokens": prev2 * v + prev,
            "previous token + type + speed": (f["type"] * SPEED_BINS + f["speed"]) * v + prev}


def count_predictions(train: dict[str, np.ndarray], val: dict[str, np.ndarray], vocab: int) -> dict[str, np.ndarray]:
    """Each count predictor's val predictions (the longer contexts back off to the previous token)."""
    most = np.full(val["target"].shape, np.bincount(train["target"], minlength=vocab).argmax())
    fit, ask = context_keys(train, vocab), context_keys(val, vocab)
    first = CountPredictor(fit["previous token"], train["target"], vocab).predict(ask["previous token"], most)
    out = {"previous token": first}
    for name in ("two previous tokens", "previous token + type + speed"):
        out[name] = CountPredictor(fit[name], train["target"], vocab).predict(ask[name], first)
    return {"most frequent": most, "repeat previous": val["prev"], **out}


def model_predictions(ckpt: Path, samples: list[dict]) -> np.ndarray:
    """A trained model's teacher-forced argmax at the same val rows as :func:`frames`."""
    foundation = load_trained(ckpt).foundation
    preds = []
    with torch.no_grad():
        for s in samples:
            batch = collate_samples([s])
            logits = foundation(batch.inputs)[0]  # [N, T, d_a]
            preds.append(logits.argmax(-1).numpy()[scored(s["tokens"].astype(np.int64))])
    return np.concatenate(preds)


def groups(val: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = {"all": np.ones(val["target"].shape, bool)}
    for kind in (AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.CYCLIST):
        for moving, word in ((True, "moving"), (False, "stopped")):
            out[f"{kind.name.lower()} {word}"] = (val["type"] == int(kind)) & (val["moving"] == moving)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(ROOT / "data" / "sumo"), help="prepared dataset (train / val caches)")
    p.add_argument("--train", type=int, default=3000, help="train scenes fitted (spread over the split)")
    p.add_argument("--val", type=int, default=128, help="val scenes scored (the CPU defaults' 128)")
    p.add_argument("--ckpt", default=None, help="a foundation checkpoint scored on the same rows")
    args = p.parse_args()
    root = Path(args.data)
    caches = {}
    for split in ("train", "val"):
        found = sorted((root / split).glob("cache-*"))
        if len(found) != 1:
            raise SystemExit(f"{root / split}: expected one cache-* folder, found {[f.name for f in found]}")
        caches[split] = found[0]
    train_set, val_set = CacheDataset(caches["train"], args.train), CacheDataset(caches["val"], args.val)
    val_samples = [val_set[i] for i in range(len(val_set))]
    train, val = frames([train_set[i] for i in range(len(train_set))]), frames(val_samples)
    vocab = int(max(train["target"].max(), val["target"].max())) + 1
    preds = count_predictions(train, val, vocab)
    if args.ckpt:
        preds["model"] = model_predictions(Path(args.ckpt), val_samples)
    rows = groups(val)
    print(f"fitted on {train['target'].size} train frames ({len(train_set)} scenes), scored on "
          f"{val['target'].size} val frames ({len(val_set)} scenes)")
    print(f"{'group':<20} {'share':>6} " + " ".join(f"{name[:16]:>16}" for name in preds))
    for name, mask in rows.items():
        if mask.any():
            accs = " ".join(f"{(preds[k][mask] == val['target'][mask]).mean():16.3f}" for k in preds)
            print(f"{name:<20} {mask.mean():6.3f} {accs}")


if __name__ == "__main__":
    main()
