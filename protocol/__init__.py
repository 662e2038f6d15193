"""Bytes and names both sides agree on: wire protocol, frames, keys. Imports no package of ours."""
