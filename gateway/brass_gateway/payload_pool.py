"""Payload files kept for reuse, per service version (see ``brass._payloads``).

A call with a large body and a large reply writes two payload files: the gateway writes the
body, the worker the reply. Writing into a file's existing pages costs a third of writing a
new file (on ``/dev/shm`` here: 0.45 ms against 1.4 ms for 4.6 MB), so the gateway keeps
both files of a finished call and hands them out again:

- a request body's file (the gateway's own) is written over by a later request body to the
  same service version;
- a reply's file (its worker's) is offered to the next call to the same service version,
  whose worker writes its reply into it (``_keys.F_REPLY_INTO``) and otherwise leaves it.

A file serves one service version only. Each service version's workers run as a user of
their own, and they see every request and reply of their service anyway, so a worker that
held on to a descriptor of an earlier file learns nothing it could not see; files never
move between services. A kept file has a new random name each time it is kept, known only
to the gateway and to the one worker it is offered to.

The pool is small: ``FILES`` files of each kind per service version, ``BYTES`` in all; the
least recently kept go first. The files are deleted when the gateway stops.
"""

from __future__ import annotations

from collections import OrderedDict

from brass._payloads import FilePayloadStore

FILES = 2                   # of each kind (request bodies, replies) per service version
BYTES = 128 * 1024 * 1024   # of all kept files
LARGEST = 32 * 1024 * 1024  # larger payloads are deleted, not kept
KINDS = ("request", "reply")


class PayloadPool:
    def __init__(self, payloads: FilePayloadStore, files: int = FILES,
                 max_bytes: int = BYTES) -> None:
        self.payloads = payloads
        self.files = files
        self.max_bytes = max_bytes
        # (service, kind) -> kept names and sizes, oldest first; all of them in ``_order``
        self._kept: dict[tuple[str, str], OrderedDict[str, int]] = {}
        self._order: OrderedDict[str, tuple[str, str]] = OrderedDict()
        self._bytes = 0

    def take(self, service: str, kind: str) -> tuple[str, int] | None:
        """A kept file of ``service`` and ``kind`` to write over, and its size (it is no
        longer the pool's), or None."""
        kept = self._kept.get((service, kind))
        if not kept:
            return None
        name, size = kept.popitem(last=True)  # the most recent: its pages are the warmest
        del self._order[name]
        self._bytes -= size
        return name, size

    def give(self, service: str, kind: str, ref: str) -> None:
        """Keep the finished payload ``ref`` (nobody reads it any more) for ``service``."""
        kept = self.payloads.keep(ref)
        if kept is not None:
            self.give_kept(service, kind, *kept)

    def take_back(self, service: str, kind: str, offered: tuple[str, int]) -> None:
        """After the call it was offered to: a kept file its worker did not write over
        goes back to the pool."""
        if self.payloads.holds(offered[0]):
            self.give_kept(service, kind, *offered)

    def withdraw(self, offered: tuple[str, int]) -> None:
        """A call it was offered to failed (its worker may still take it): delete it, so
        that a worker taking it later writes a new file instead."""
        self.payloads.discard(offered[0])

    def give_kept(self, service: str, kind: str, name: str, size: int) -> None:
        """Keep a kept file (``FilePayloadStore.keep``'s name and size)."""
        assert kind in KINDS
        if size > LARGEST:
            self.payloads.discard(name)
            return
        kept = self._kept.setdefault((service, kind), OrderedDict())
        kept[name] = size
        self._order[name] = (service, kind)
        self._bytes += size
        while len(kept) > self.files:
            self._drop(next(iter(kept)))
        while self._bytes > self.max_bytes and self._order:
            self._drop(next(iter(self._order)))

    def _drop(self, name: str) -> None:
        key = self._order.pop(name)
        self._bytes -= self._kept[key].pop(name)
        self.payloads.discard(name)

    def close(self) -> None:
        """Delete every kept file."""
        while self._order:
            self._drop(next(iter(self._order)))
