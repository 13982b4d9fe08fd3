"""The resource routers."""
