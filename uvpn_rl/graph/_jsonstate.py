"""JSON checkpoints of the small ``state_dict`` of the graph's writers and sampler."""

from __future__ import annotations

import json
from pathlib import Path


class JsonStateMixin:
    """``dumps(path)`` writes ``self.state_dict()`` as JSON to ``path / _state_file`` (creating ``path``);
    ``loads(path)`` reads it back through ``self.load_state_dict``. Put it before the TorchRL base class."""

    _state_file: str

    def dumps(self, path):
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        with open(path / self._state_file, "w") as f:
            json.dump(self.state_dict(), f)

    def loads(self, path):
        with open(Path(path) / self._state_file) as f:
            self.load_state_dict(json.load(f))
