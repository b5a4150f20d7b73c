"""The live browser view of a device, its scene and its loop, with a scene editor after the
planar-robot report's environment program (``docs/web.md``).

``host.web.serve(dev)`` serves it for any open device (``host.connect(..., web=PORT)`` and
``python -m host run|demo --web [PORT]`` do it for the device's whole session) on 127.0.0.1
(unless told another address) from a thread of its own: the device and the scene
(3-D for SPBS and HIPHAD, 2-D for the planar devices, with a pixel grid drawn as its effect
map), the rendered force at the tool, joint torques against their limits, contact and
penetration, the loop's rate, percentiles, link counters and faults, a scrolling plot of
position and force, and the editor, whose scenes reach the running loop through
``HapticDevice.set_scene``. Everything the page loads ships in ``host/web/static``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from host.session import HapticDevice
    from host.web.server import WebView

#: the address the view binds to unless told otherwise
WEB_HOST = "127.0.0.1"
#: the port of ``--web`` without a number, and of ``web=True``
DEFAULT_WEB_PORT = 8765


def serve(dev: HapticDevice, host: str = WEB_HOST, port: int = DEFAULT_WEB_PORT) -> WebView:
    """Serve the live view of ``dev`` (an open ``HapticDevice``) on ``host:port`` (port 0: any
    free one) from a thread of its own, until ``view.stop()``; its address is ``view.url``.
    ConfigurationError if it cannot bind (the port is taken)."""
    from host.web.server import WebView

    return WebView(dev, host, port).start()


def __getattr__(name: str):
    if name == "WebView":  # aiohttp is imported only when a view is served
        from host.web.server import WebView

        return WebView
    raise AttributeError(name)


__all__ = ["DEFAULT_WEB_PORT", "WEB_HOST", "WebView", "serve"]
