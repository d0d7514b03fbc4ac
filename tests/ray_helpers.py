"""Ray in tests: a throw-away auth token instead of ~/.ray/auth_token.

Ray 2.60 turns token authentication on for every new local instance and, without a token, writes one
to ~/.ray/auth_token. Tests hand it a random token through RAY_AUTH_TOKEN instead (subprocesses that
join the instance inherit it). Ray reads its auth settings once per process, so after changing the
variables the cached config and token are refreshed, as Ray's own tests do
(ray/_private/authentication_test_utils.py).
"""

from __future__ import annotations

import contextlib
import os
import secrets

_VARS = ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")


def _refresh() -> None:
    from ray._raylet import AuthenticationTokenLoader, Config

    Config.initialize("")
    AuthenticationTokenLoader.instance().reset_cache()


@contextlib.contextmanager
def throwaway_token():
    """Token auth with a fresh random token for the duration (the environment is restored after)."""
    saved = {k: os.environ.get(k) for k in _VARS}
    os.environ.update({"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)})
    os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
    _refresh()
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        _refresh()
