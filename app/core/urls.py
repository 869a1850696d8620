"""URLs as they may be shown: a database or Redis URL carries its password (`redis://:pw@host`,
`postgresql+psycopg://user:pw@host/db`, `?password=pw`), and what a command prints or logs ends up
in terminals, CI logs and journald, where the password must not."""

from __future__ import annotations

from urllib.parse import parse_qsl, urlencode, urlsplit

MASK = "***"
# Query keys that carry a secret in the URL forms our engines read (redis-py, libpq, psycopg).
_SECRET_KEYS = {"password", "passwd", "pwd", "sslpassword"}


def redact_url(url: str | None) -> str:
    """The URL with every password replaced by ***; the user, host, port, path and other query keys
    stay, so an administrator still sees which server is meant."""
    if not url:
        return url or ""
    try:
        parts = urlsplit(url)
    except ValueError:  # not a URL we can take apart: show nothing of it rather than a secret
        return MASK
    out = url
    userinfo, at, host = parts.netloc.rpartition("@")
    if at and ":" in userinfo:
        # Text surgery, not urlunsplit: that would turn sqlite:////abs/path into sqlite://abs/path.
        out = out.replace(f"//{parts.netloc}", f"//{userinfo.split(':', 1)[0]}:{MASK}@{host}", 1)
    if parts.query:
        pairs = parse_qsl(parts.query, keep_blank_values=True)
        if any(k.lower() in _SECRET_KEYS for k, _ in pairs):
            query = urlencode([(k, MASK if k.lower() in _SECRET_KEYS else v) for k, v in pairs], safe="*")
            head = out.partition("?")[0]
            fragment = f"#{parts.fragment}" if parts.fragment else ""
            out = f"{head}?{query}{fragment}"
    return out
