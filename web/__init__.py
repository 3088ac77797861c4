"""The 3D browser view (viser) of a jointguard monitoring session.

```python
from web import Viewer, ViewerConfig
v = Viewer(backend, ViewerConfig(host="127.0.0.1", port=8080, token=None, pose_hz=30.0))
v.start(); print(v.url); ...; v.stop()
```
`backend` implements `web.protocol.MonitorBackend` (the app's session).
"""

from .config import ViewerConfig
from .protocol import JointMeta, MonitorBackend, ViewFrame
from .viewer import Viewer

__all__ = ["JointMeta", "MonitorBackend", "ViewFrame", "Viewer", "ViewerConfig"]
