"""The dashboard: HTML pages over the JSON API, the static files they load, and /docs from local assets."""

from server.ui.routes import install

__all__ = ["install"]
