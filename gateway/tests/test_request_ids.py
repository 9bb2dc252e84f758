"""Request ids the gateway makes: 24 hex digits, none repeated, also across the batches of
random bytes they are cut from."""

from __future__ import annotations

from brass_gateway.calls import _RandomIds


def test_ids_are_hex_of_96_bits_and_do_not_repeat_across_batches():
    ids = _RandomIds(batch=4)
    made = [ids() for _ in range(50)]
    assert all(len(i) == 24 and int(i, 16) >= 0 for i in made)
    assert len(set(made)) == len(made)
