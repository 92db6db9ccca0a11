"""What the service echoes of a client's text: bounded in length, and writable as UTF-8 JSON."""

#: Characters of a message, or of an input, that an error answer echoes at most.
MAX_ECHO = 300


def short(text, limit=MAX_ECHO) -> str:
    """`text` as a string of at most about `limit` characters (the rest counted, not echoed)."""
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text) - limit:,} more characters)"


def json_bytes(text: str) -> bytes:
    """JSON text as UTF-8 bytes; a lone surrogate (only ever inside a string) goes out as its JSON
    escape, ``\\ud800``, instead of failing the encoding (a 500)."""
    return text.encode("utf-8", "backslashreplace")
