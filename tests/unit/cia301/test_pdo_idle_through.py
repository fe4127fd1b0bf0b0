"""``PdoService.idle_through`` keeps, per PDO configuration, which objects each event-driven TPDO maps.

The sets are made when the PDO parameters are read (``PdoService._loaded``); these tests hold the answer to the
rule written out (every valid event-driven TPDO maps only stable objects, has no change pending, and samples what
it last sent) through remaps, TPDOs made valid or not valid, new readers and changed values.
"""

from __future__ import annotations

import random

from canopen_dict.spec import Value
from epos.cia301.nmt import NmtState

from .test_pdo import Node

STATUSWORD = (0x6041, 0)
STABLE = frozenset({STATUSWORD})


def _idle_by_the_rule(node: Node, stable: frozenset[tuple[int, int]]) -> bool:
    """What ``idle_through(True, stable)`` answers, from the service's TPDOs and the store's values."""
    pdo = node.pdo
    if pdo._latched:
        return False
    for tpdo in pdo.tpdos:
        if not (tpdo.valid and tpdo.event_driven):
            continue
        if tpdo.change_pending or tpdo.last_data is None:
            return False
        if any((entry.index, entry.subindex) not in stable for entry in tpdo.entries):
            return False
        data = b"".join(
            int(node.store.get(entry.index, entry.subindex)).to_bytes(entry.size or 0, "little", signed=entry.signed)  # type: ignore[arg-type]
            for entry in tpdo.entries
        )
        if data != tpdo.last_data:
            return False
    return True


def _remap(node: Node, number: int, words: tuple[int, ...]) -> None:
    """Remap TPDO ``number`` in Pre-operational, as CiA 301's procedure does (the PDO made not valid meanwhile)."""
    comm, mapping = 0x1800 + number - 1, 0x1A00 + number - 1
    cob_id = int(node.store.get(comm, 1))  # type: ignore[arg-type]
    node.nmt = NmtState.PRE_OPERATIONAL
    node.sdo(comm, 1, cob_id | 0x80000000)
    node.sdo(mapping, 0, 0)
    for sub, word in enumerate(words, start=1):
        node.sdo(mapping, sub, word)
    node.sdo(mapping, 0, len(words))
    node.sdo(comm, 1, cob_id & ~0x80000000)


def test_idle_through_follows_a_remap_of_an_event_tpdo() -> None:
    node = Node()
    node.set(0x6041, 0x0237)
    node.start(0)  # TPDO 1 (event-driven, the statusword) sent once
    assert node.pdo.idle_through(True, STABLE)
    assert not node.pdo.idle_through(True, frozenset())
    _remap(node, 1, (0x60410010, 0x60640020))
    node.start(1000)
    assert not node.pdo.idle_through(True, STABLE)  # 0x6064 is not among the stable objects
    assert node.pdo.idle_through(True, STABLE | {(0x6064, 0)})
    _remap(node, 1, (0x60410010,))
    node.start(2000)
    assert node.pdo.idle_through(True, STABLE)


def test_idle_through_follows_tpdos_made_valid_and_not_valid() -> None:
    node = Node()
    node.start(0)
    assert node.pdo.idle_through(True, STABLE)
    node.sdo(0x1801, 1, 0x40000281)  # TPDO 2 (event-driven: statusword, 0x6061) exists now
    assert not node.pdo.idle_through(True, STABLE)  # not sent yet
    node.pdo.advance(100, True)
    assert not node.pdo.idle_through(True, STABLE)  # sent, but it maps 0x6061
    assert node.pdo.idle_through(True, STABLE | {(0x6061, 0)})
    node.sdo(0x1801, 1, 0xC0000281)  # and not again
    assert node.pdo.idle_through(True, STABLE)
    node.sdo(0x1800, 2, 1)  # TPDO 1 synchronous: no event-driven TPDO left
    assert node.pdo.idle_through(True, frozenset())


def test_idle_through_samples_with_a_reader_installed_later() -> None:
    node = Node()
    node.set(0x6041, 0x0237)
    node.start(0)
    assert node.pdo.idle_through(True, STABLE)
    value: list[Value] = [0x0237]
    node.store.add_reader(0x6041, 0, lambda: value[0])
    assert node.pdo.idle_through(True, STABLE)
    value[0] = 0x0637
    assert not node.pdo.idle_through(True, STABLE)


def test_idle_through_is_the_rule_through_random_changes() -> None:
    rng = random.Random(7)
    node = Node()
    node.start(0)
    now_us = 0
    mappings = ((0x60410010,), (0x60410010, 0x60610008), (0x60410010, 0x60640020), (0x60610008,))
    stables = (STABLE, STABLE | {(0x6061, 0)}, frozenset({STATUSWORD, (0x6061, 0), (0x6064, 0)}), frozenset())
    for _ in range(300):
        op = rng.randrange(5)
        if op == 0:
            _remap(node, rng.randrange(1, 5), rng.choice(mappings))
            node.nmt = NmtState.OPERATIONAL
            node.pdo.on_enter_operational(now_us)
        elif op == 1:
            number = rng.randrange(1, 5)
            cob_id = int(node.store.get(0x1800 + number - 1, 1))  # type: ignore[arg-type]
            node.sdo(0x1800 + number - 1, 1, cob_id ^ 0x80000000)
        elif op == 2:
            node.set(rng.choice((0x6041, 0x6061, 0x6064)), rng.randrange(3))
        else:
            now_us += 100
            node.pdo.advance(now_us, True)
        for stable in stables:
            assert node.pdo.idle_through(True, stable) is _idle_by_the_rule(node, stable)
