"""bikvil message contracts: every message that crosses the bus is defined once here."""
from .common import SCHEMA_VERSION, Ack, ErrorReply, Header, Message, NDArray, Progress
from .codec import DecodeError, all_messages, decode, encode

__all__ = ["SCHEMA_VERSION", "Ack", "ErrorReply", "Header", "Message", "NDArray", "Progress",
           "DecodeError", "all_messages", "decode", "encode"]
