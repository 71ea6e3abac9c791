"""LatestSlot, the node's latest-frame mailbox, without DDS: a put replaces the waiting item and
hands it back, the worker gets only the latest, close wakes it and hands back what waited."""

import threading

from maptr_ros.ros.latest_slot import LatestSlot


def test_put_replaces_and_take_gets_the_latest():
    slot = LatestSlot()
    assert slot.put("a") is None
    assert slot.put("b") == "a"  # replaced: the node counts it as dropped
    assert slot.waiting
    assert slot.take() == "b" and not slot.waiting
    assert slot.put("c") is None


def test_a_waiting_worker_wakes_for_an_item_and_for_close():
    slot = LatestSlot()
    got = []
    worker = threading.Thread(target=lambda: got.extend(iter(slot.take, None)))
    worker.start()
    slot.put(1)
    for _ in range(500):  # the worker took it (no fixed sleep: wait for the condition)
        if got == [1]:
            break
        threading.Event().wait(0.01)
    assert got == [1]
    assert slot.close() is None
    worker.join(timeout=5)
    assert not worker.is_alive() and got == [1]


def test_close_hands_back_the_waiting_item_and_open_accepts_again():
    slot = LatestSlot()
    slot.put("pending")
    assert slot.close() == "pending"  # the node cancels its decodes
    assert slot.take() is None and not slot.waiting  # closed: the worker ends
    slot.open()
    slot.put("next")
    assert slot.take() == "next"


def test_a_closed_slot_takes_nothing():
    slot = LatestSlot()
    slot.close()
    assert slot.put("late") == "late"  # a set completed while deactivating: dropped at once
    assert slot.take() is None and slot.close() is None
    slot.open()
    assert slot.put("fresh") is None and slot.take() == "fresh"
