"""The API key: generated on first start, kept 0600 in the state directory.

Accepted as `X-Api-Key` (OctoPrint and the slicers), `Authorization: Bearer` and `?apikey=`.
A missing key is 401, a wrong one 403, as OctoPrint clients expect. Clients in one of
`server.trusted_networks` (none by default) need no key.
"""
from __future__ import annotations

import hmac
import ipaddress
import os
import secrets
from pathlib import Path

from fastapi import HTTPException, Request

KEY_FILE = "api_key"


def load_or_create_key(state_dir: Path) -> str:
    path = state_dir / KEY_FILE
    state_dir.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        key = path.read_text().strip()
        if key:
            if path.stat().st_mode & 0o077:
                os.chmod(path, 0o600)  # someone loosened it; the key is a password
            return key
        path.unlink()
        return load_or_create_key(state_dir)
    key = secrets.token_hex(16).upper()  # the shape of OctoPrint's keys; slicers accept it
    with os.fdopen(fd, "w") as fh:
        fh.write(key + "\n")
    return key


def presented_key(request: Request) -> str | None:
    header = request.headers.get("x-api-key")
    if header:
        return header.strip()
    auth = request.headers.get("authorization", "")
    scheme, _, value = auth.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    return request.query_params.get("apikey") or None


def is_trusted(host: str | None, networks) -> bool:
    """True when the client address `host` lies in one of `networks`."""
    if not networks or not host:
        return False
    try:
        address = ipaddress.ip_address(host)
    except ValueError:  # a unix socket or test client name, not an address
        return False
    if getattr(address, "ipv4_mapped", None) is not None:
        address = address.ipv4_mapped  # ::ffff:127.0.0.1 on a dual-stack socket
    return any(address.version == net.version and address in net for net in networks)


def require_key(expected: str, trusted_networks=()):
    """A FastAPI dependency that lets only requests carrying `expected` through (or coming
    from a trusted network)."""
    expected_bytes = expected.encode()
    networks = tuple(trusted_networks)

    async def check(request: Request) -> None:  # async: no threadpool hop per request
        if networks and is_trusted(request.client.host if request.client else None, networks):
            return
        given = presented_key(request)
        if given is None:
            raise HTTPException(401, "an API key is needed (X-Api-Key header, "
                                     "Authorization: Bearer, or ?apikey=)",
                                headers={"WWW-Authenticate": "Bearer"})
        if not hmac.compare_digest(given.encode(), expected_bytes):
            raise HTTPException(403, "the API key is not valid")

    return check
