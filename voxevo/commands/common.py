"""Provides what the commands share: CliError, the --server/--token options and a service client."""

from __future__ import annotations

import argparse
import os
from typing import Any

from server import DEFAULT_PORT

DEFAULT_SERVER = f"http://127.0.0.1:{DEFAULT_PORT}"  # `voxevo serve`'s address on this machine


class CliError(Exception):
    """A user error: printed as one line on stderr, exit code 2."""


def server_url(text: str) -> str:
    """A server URL as --server takes it: http:// or https:// and a host (argparse's type check, so a
    URL without its scheme is one error line, not five retries of a request that cannot be sent)."""
    from urllib.parse import urlsplit

    parts = urlsplit(text.strip())
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a server URL: it needs http:// or https:// and a host, e.g. {DEFAULT_SERVER}")
    return text.strip()


def server_args(p: argparse.ArgumentParser, token_help: str = "bearer token (default $VOXEVO_TOKEN)") -> None:
    """Adds --server (default $VOXEVO_SERVER or DEFAULT_SERVER) and --token (default $VOXEVO_TOKEN)."""
    p.add_argument("--server", type=server_url, default=os.environ.get("VOXEVO_SERVER", DEFAULT_SERVER),
                   help=f"server URL (default $VOXEVO_SERVER or {DEFAULT_SERVER})")
    p.add_argument("--token", default=os.environ.get("VOXEVO_TOKEN"), help=token_help)


def client(args: argparse.Namespace) -> Any:
    """A ServiceClient for the command's --server and --token."""
    from worker.client import ServiceClient

    return ServiceClient(args.server, args.token)
