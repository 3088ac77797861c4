"""`/docs` (Swagger UI) and `/redoc` (ReDoc) served with no network: their scripts,
styles and icon come from the installed `fastapi-offline` package, not from a CDN.

`install_offline_docs(app)` replaces FastAPI's default documentation routes (which load
their assets from jsDelivr and fonts from Google) with routes on the same paths whose
pages only reference `/docs-assets/...` on this server.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

__all__ = ["ASSETS_URL", "install_offline_docs"]

ASSETS_URL = "/docs-assets"
_PAGES = ("/docs", "/redoc")
# Also forbids anything the bundles would fetch from elsewhere (ReDoc's footer logo).
CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval' blob:; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
    "worker-src 'self' blob:; connect-src 'self'"
)


def _local_only(page: HTMLResponse) -> HTMLResponse:
    """The page with a Content-Security-Policy that allows this server only."""
    html = bytes(page.body).decode()
    meta = f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
    html = html.replace("<head>", f"<head>\n{meta}", 1)
    return HTMLResponse(html, headers={"Content-Security-Policy": CSP})


def _assets_dir() -> Path:
    import fastapi_offline

    return Path(fastapi_offline.__file__).parent / "static"


def install_offline_docs(app: FastAPI) -> None:
    """Serve `/docs` and `/redoc` from local assets (idempotent per app)."""
    assets = _assets_dir()
    app.router.routes[:] = [r for r in app.router.routes if getattr(r, "path", None) not in _PAGES]
    app.mount(ASSETS_URL, StaticFiles(directory=assets), name="docs-assets")
    title = app.title
    openapi = app.openapi_url or "/openapi.json"
    icon = f"{ASSETS_URL}/favicon.png"

    @app.get("/docs", include_in_schema=False)
    async def swagger() -> HTMLResponse:
        return _local_only(
            get_swagger_ui_html(
                openapi_url=openapi,
                title=f"{title} — API",
                swagger_js_url=f"{ASSETS_URL}/swagger-ui-bundle.js",
                swagger_css_url=f"{ASSETS_URL}/swagger-ui.css",
                swagger_favicon_url=icon,
            )
        )

    @app.get("/redoc", include_in_schema=False)
    async def redoc() -> HTMLResponse:
        return _local_only(
            get_redoc_html(
                openapi_url=openapi,
                title=f"{title} — API",
                redoc_js_url=f"{ASSETS_URL}/redoc.standalone.js",
                redoc_favicon_url=icon,
                with_google_fonts=False,
            )
        )
