"""The landing page, the offline Swagger UI and their static files (all from the package)."""

from __future__ import annotations

import logging

from fastapi import APIRouter
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from starlette.requests import Request
from starlette.responses import Response
from starlette.staticfiles import StaticFiles

from handviz.api.errors import ApiError
from handviz.resources import resource_dir

log = logging.getLogger("handviz.api")

#: The static files (web_assets/: the checkout's, or a wheel's copy; HANDVIZ_WEB_ASSETS overrides).
WEB_ASSETS = resource_dir("web_assets")

router = APIRouter(include_in_schema=False)

for _sub in ("api", "docs"):
    _folder = WEB_ASSETS / _sub
    if _folder.is_dir():
        router.mount(f"/assets/{_sub}", StaticFiles(directory=_folder), name=f"assets-{_sub}")
    else:
        log.warning("static files not found at %s; set HANDVIZ_WEB_ASSETS", _folder)


@router.get("/")
async def landing() -> Response:
    index = WEB_ASSETS / "api" / "index.html"
    if not index.is_file():
        raise ApiError(404, "not_found", f"the landing page is missing: {index}")
    return HTMLResponse(index.read_text())


@router.get("/docs")
async def docs(request: Request) -> Response:
    root = request.scope.get("root_path", "").rstrip("/")
    return get_swagger_ui_html(
        openapi_url=f"{root}/openapi.json",
        title="handviz REST service - docs",
        swagger_js_url=f"{root}/assets/docs/swagger-ui-bundle.js",
        swagger_css_url=f"{root}/assets/docs/swagger-ui.css",
        swagger_favicon_url=f"{root}/assets/docs/favicon-32x32.png",
        swagger_ui_parameters={"validatorUrl": None, "tryItOutEnabled": True},
    )
