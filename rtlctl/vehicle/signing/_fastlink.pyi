"""Types of the native signing path (_fastlink.c)."""

from typing import TypedDict

class Link:
    def __init__(self, fd: int, key: bytes, link_id: int, ticks: int, clock: int,
                 streams: dict[tuple[int, int, int], int], peers: list[tuple[str, int]],
                 learn_peers: bool) -> None: ...
    def start(self, mavsdk: int, pass_fn: int, subscribe_fn: int, unsubscribe_fn: int) -> None: ...
    def stop(self, wake: tuple[str, int]) -> None: ...
    def state(self) -> _State: ...
    def verify(self, data: bytes) -> bytes: ...
    def sign(self, data: bytes) -> bytes: ...

class _State(TypedDict):
    counts: dict[str, int]
    streams: dict[tuple[int, int, int], int]
    ticks: int
    clock: int
    signed_ids: set[int]
    unsigned_ids: set[int]
