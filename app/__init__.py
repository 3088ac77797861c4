"""The monitor: session loop, HTTP API and command line (see docs/app.md).

```python
from app import AppSettings, Session, create_app
with Session(AppSettings(fast=True)) as s:   # the simulated humanoid, detector, reaction
    hit_id = s.hit("r_arm_wr_p_link", intensity="hard")
    app = create_app(s)                      # FastAPI; serve it with uvicorn
```
"""

from importlib import import_module
from typing import Any

# Lazy (PEP 562): `jointguard --help` should not have to import MuJoCo and FastAPI.
_EXPORTS = {
    "AppSettings": "app.settings",
    "load_settings": "app.settings",
    "Session": "app.session",
    "create_app": "app.api",
    "Sink": "app.sinks",
    "Controls": "app.sources",
    "JointSpec": "app.sources",
    "SimSource": "app.sources",
    "Source": "app.sources",
    "SourceCycle": "app.sources",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'app' has no attribute {name!r}")
