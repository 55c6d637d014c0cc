"""The one error type of ingest: an HTTP status, a machine code and a message naming what is wrong and where."""
from __future__ import annotations


class IngestError(Exception):
    """A refused request. ``status`` is the HTTP status (4xx), ``code`` a short machine-readable reason,
    ``where`` the form field, file or archive member at fault (may be empty)."""

    def __init__(self, status: int, code: str, message: str, where: str = ""):
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message
        self.where = where

    def to_json(self) -> dict:
        out = {"error": self.code, "message": self.message}
        if self.where:
            out["where"] = self.where
        return out


def bad(code: str, message: str, where: str = "", status: int = 400) -> IngestError:
    return IngestError(status, code, message, where)
