"""Reading a ``multipart/form-data`` upload as it streams in, never holding more than the limit.

The body (``Content-Length`` or chunked) is fed piece by piece to python-multipart's streaming parser. At most
``max_file`` bytes of the one file part and ``max_field`` bytes of each text field are kept; the whole body may
carry at most ``max_file + max_extra`` bytes (part headers, boundaries, fields). The first piece past a bound
ends the read with a 413: the rest of the body is never read, so an over-limit upload costs at most the limit
plus one network read.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import AsyncIterator

from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, parse_options_header

from .errors import IngestError


@dataclass
class Form:
    """The text fields and the one file of an upload; ``read`` counts the body bytes taken from the client."""

    fields: dict[str, str] = field(default_factory=dict)
    filename: str | None = None
    file_field: str | None = None
    data: bytearray = field(default_factory=bytearray)
    read: int = 0


def _too_large(what: str, limit: int, where: str) -> IngestError:
    return IngestError(413, "too_large", f"{what} is larger than the limit of {limit} bytes", where)


class _Collector:
    """Callbacks of the multipart parser, filling a :class:`Form` within bounds."""

    def __init__(self, form: Form, max_file: int, max_field: int, max_fields: int):
        self.form, self.max_file, self.max_field, self.max_fields = form, max_file, max_field, max_fields
        self.headers: dict[bytes, bytes] = {}
        self.hname, self.hvalue = bytearray(), bytearray()
        self.name: str = ""
        self.is_file = False
        self.value = bytearray()
        self.ended = False

    def callbacks(self) -> dict:
        return {"on_part_begin": self.part_begin, "on_header_field": self.header_field,
                "on_header_value": self.header_value, "on_header_end": self.header_end,
                "on_headers_finished": self.headers_finished, "on_part_data": self.part_data,
                "on_part_end": self.part_end, "on_end": self.end}

    def part_begin(self) -> None:
        self.headers, self.value, self.is_file, self.name = {}, bytearray(), False, ""

    def header_field(self, data: bytes, start: int, end: int) -> None:
        self.hname += data[start:end]

    def header_value(self, data: bytes, start: int, end: int) -> None:
        self.hvalue += data[start:end]

    def header_end(self) -> None:
        self.headers[bytes(self.hname).lower()] = bytes(self.hvalue)
        self.hname, self.hvalue = bytearray(), bytearray()

    def headers_finished(self) -> None:
        disp, params = parse_options_header(self.headers.get(b"content-disposition", b""))
        if disp != b"form-data" or b"name" not in params:
            raise IngestError(400, "bad_request", "a multipart part has no 'Content-Disposition: form-data; "
                              "name=...' header", "body")
        self.name = params[b"name"].decode("utf-8", "replace")
        if b"filename" in params:
            if self.form.filename is not None:
                raise IngestError(400, "bad_request", "the form carries more than one file (send one per "
                                  "upload)", self.name)
            self.is_file = True
            self.form.filename = params[b"filename"].decode("utf-8", "replace")
            self.form.file_field = self.name
        elif len(self.form.fields) >= self.max_fields:
            raise IngestError(400, "bad_request", f"the form has more than {self.max_fields} fields", self.name)

    def part_data(self, data: bytes, start: int, end: int) -> None:
        if self.is_file:
            if len(self.form.data) + (end - start) > self.max_file:
                raise _too_large(f"file {self.form.filename!r}", self.max_file, "file")
            self.form.data += data[start:end]
        else:
            if len(self.value) + (end - start) > self.max_field:
                raise _too_large(f"form field {self.name!r}", self.max_field, self.name)
            self.value += data[start:end]

    def part_end(self) -> None:
        if not self.is_file:
            try:
                self.form.fields[self.name] = self.value.decode("utf-8")
            except UnicodeDecodeError:
                raise IngestError(400, "bad_request", f"form field {self.name!r} is not UTF-8 text",
                                  self.name) from None

    def end(self) -> None:
        self.ended = True


async def read_form(content_type: str, content_length: str | None, stream: AsyncIterator[bytes], max_file: int,
                    max_extra: int, max_field: int = 4096, max_fields: int = 10) -> Form:
    """The fields and file of a multipart body read from ``stream``; IngestError 400/413 when it is not one
    or exceeds a bound (the stream is then left unread)."""
    ctype, params = parse_options_header(content_type or "")
    boundary = params.get(b"boundary")
    if ctype == b"application/x-www-form-urlencoded":   # a form without any file part
        raise IngestError(422, "missing_field", "missing form field 'file' (send the bundle zip or trajectory "
                          ".npz as multipart/form-data)", "file")
    if ctype != b"multipart/form-data" or not boundary:
        raise IngestError(400, "bad_request", "the body is not a multipart form (send Content-Type: "
                          "multipart/form-data with fields 'task' and 'file')", "body")
    limit = max_file + max_extra
    if content_length and content_length.isdigit() and int(content_length) > limit:
        raise _too_large(f"the upload ({content_length} bytes)", max_file, "file")
    form = Form()
    c = _Collector(form, max_file, max_field, max_fields)
    parser = MultipartParser(boundary, c.callbacks())
    async for piece in stream:
        form.read += len(piece)
        if form.read > limit:
            raise _too_large("the upload", max_file, "file")
        try:
            parser.write(piece)
        except MultipartParseError as e:
            raise IngestError(400, "bad_request", f"the body is not a valid multipart form ({e})", "body") from None
        if c.ended:
            break
    if not c.ended:
        raise IngestError(400, "bad_request", "the multipart body ends before its closing boundary (truncated)",
                          "body")
    return form
