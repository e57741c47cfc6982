"""The visual search's learnt model (Sec. 4.3, Eq. 9): P(obj_new | vm_ms) and P(obj_seeing | p_vs),
per FoV, and its file (services/gaze/data/search-v1.json).

Apart from services/gaze/search.py (the search as a gaze strategy) so that the model loader
(services/models.py) reads it without importing the strategy, which itself reads the loader.
"""
from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT_VERSION = 1
DATA_DIR = Path(__file__).parent / "data"
DEFAULT_PATH = DATA_DIR / "search-v1.json"
MAX_COUNT = 5               # P(obj_new | vm_ms) is learnt for 0, 1, ..., MAX_COUNT (or more) objects


@dataclass(frozen=True, eq=False)
class SearchModel:
    """P(obj_new | vm_ms) and P(obj_seeing | p_vs, obj_new), learnt for the paper's FoVs.

    fovs (F, 2) degrees; p_new (F, MAX_COUNT + 1) by objects in memory reachable by the arm;
    p_see {side: (F, K)} by search region; regions {side: (K, 3)} m; meta: how, seed, counts."""
    fovs: np.ndarray
    p_new: np.ndarray
    p_see: dict[str, np.ndarray]
    regions: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def fov_index(self, fov) -> int:
        """The learnt FoV nearest to `fov` (Euclidean in degrees): a FoV between the paper's
        takes the probabilities of the closest one."""
        return int(np.argmin(np.hypot(*(self.fovs - np.asarray(fov, float)).T)))

    def prob_new(self, fov, n_objects: int) -> float:
        return float(self.p_new[self.fov_index(fov), min(int(n_objects), MAX_COUNT)])

    def prob_see(self, fov, side: str, region: int) -> float:
        return float(self.p_see[side][self.fov_index(fov), region])

    def to_json(self) -> dict:
        return {"format_version": FORMAT_VERSION, "fovs": self.fovs.tolist(), "p_new": self.p_new.tolist(),
                "p_see": {s: v.tolist() for s, v in self.p_see.items()},
                "regions": {s: v.tolist() for s, v in self.regions.items()}, "meta": self.meta}

    def save(self, path: str | Path) -> None:
        """Write the model as JSON, one top-level field per line."""
        d = self.to_json()
        Path(path).write_text("{\n" + ",\n".join(f" {json.dumps(k)}: {json.dumps(v)}" for k, v in d.items()) + "\n}\n")

    @classmethod
    def load(cls, path: str | Path) -> "SearchModel":
        """Read a model written by `save`; a wrong format version or a missing field is an error."""
        path = Path(path)
        try:
            d = json.loads(path.read_text())
            if d.get("format_version") != FORMAT_VERSION:
                raise ValueError(f"{path}: search model format {d.get('format_version')!r}, this code reads {FORMAT_VERSION}")
            return cls(np.asarray(d["fovs"], float), np.asarray(d["p_new"], float),
                       {s: np.asarray(v, float) for s, v in d["p_see"].items()},
                       {s: np.asarray(v, float) for s, v in d["regions"].items()}, d.get("meta", {}))
        except FileNotFoundError:
            raise FileNotFoundError(f"search model {path} does not exist; make it with `gazelab learn search`") from None
        except (KeyError, json.JSONDecodeError) as e:
            raise ValueError(f"{path} is not a search model file ({e})") from None


@functools.cache
def default_search_model() -> SearchModel:
    """The shipped search model (data/search-v1.json), loaded once."""
    return SearchModel.load(DEFAULT_PATH)
