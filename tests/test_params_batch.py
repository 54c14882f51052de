"""The pipelined writer's bookkeeping, against a model of an in-order, lossy link (no network).

PARAM_SET and PARAM_REQUEST_READ go out together, and the echo and the read's answer are both
PARAM_VALUE for the same name. What must hold whatever is lost: a write counts as verified only
when a read's answer carries the new value, as refused only when the vehicle handled a PARAM_SET
and kept another value, and as "not taken" (send it again) only when the vehicle holds another
value with no PARAM_SET of ours still to be handled — and an answer to an earlier batch's request
is never counted for a later batch.
"""

from __future__ import annotations

from dataclasses import dataclass

from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.params.batch import (
    MAX_CONTRADICTIONS,
    Job,
    Ledger,
    Verdict,
    judge_write,
    proves_refusal,
    settled,
)

OLD, NEW = 0, 1


@dataclass
class Answer:
    slot: int  # the request it answers
    value: int


def vehicle(slots: list[bool], delivered: list[bool], refuse_sets: int) -> tuple[list[Answer],
                                                                                   list[int]]:
    """Answers (in order, before answer loss) and the value after each request. The vehicle
    refuses its first `refuse_sets` PARAM_SETs (PX4 ignoring a wrong type, the sim's
    refuse-next-param); -1 refuses them all."""
    value, handled_sets = OLD, 0
    answers, after = [], []
    for i, (is_set, ok) in enumerate(zip(slots, delivered, strict=True)):
        if ok:
            if is_set:
                handled_sets += 1
                if refuse_sets != -1 and handled_sets > refuse_sets:
                    value = NEW
            answers.append(Answer(i, value))
        after.append(value)
    return answers, after


@st.composite
def scenarios(draw: st.DrawFn) -> tuple[list[bool], list[Answer], list[int], int, list[int]]:
    rounds = draw(st.lists(st.booleans(), min_size=1, max_size=6))  # True: set + read
    slots: list[bool] = []
    for i, with_set in enumerate(rounds):
        slots += [True, False] if (with_set or i == 0) else [False]
    delivered = draw(st.lists(st.booleans(), min_size=len(slots), max_size=len(slots)))
    refuse = draw(st.sampled_from([0, 0, 1, 2, -1]))
    answers, after = vehicle(slots, delivered, refuse)
    back = draw(st.lists(st.booleans(), min_size=len(answers), max_size=len(answers)))
    arrived = [a for a, ok in zip(answers, back, strict=True) if ok]
    n = draw(st.integers(0, len(arrived)))  # how many have arrived so far
    arrived = arrived[:n]
    # Lower bounds as the writer computes them: anything from the positional bound (the k-th
    # answer is at slot k or later) up to the true slot.
    lbs: list[int] = []
    for k, a in enumerate(arrived):
        floor = max(k, lbs[-1] + 1 if lbs else 0)
        lbs.append(draw(st.integers(min(floor, a.slot), a.slot)))
    return slots, arrived, after, refuse, lbs


@settings(max_examples=600, deadline=None)
@given(scenarios())
def test_verdicts_are_never_wrong(
    case: tuple[list[bool], list[Answer], list[int], int, list[int]],
) -> None:
    slots, arrived, after, _refuse, lbs = case
    matches = [a.value == NEW for a in arrived]
    refusal_seen = any(proves_refusal(slots, matches[: k + 1], lbs[: k + 1])
                       for k in range(len(matches)))
    verdict = judge_write(slots, matches, lbs, refusal_seen, 0)
    final = after[-1]  # once every request sent so far is handled
    if verdict is Verdict.VERIFIED:
        assert final == NEW
        assert any(not slots[a.slot] and a.value == NEW for a in arrived), "no read answer"
    if verdict is Verdict.REFUSED:
        assert any(slots[a.slot] and a.value != NEW for a in arrived), "no echo refused"
        assert final == arrived[-1].value != NEW
    if verdict is Verdict.NOT_TAKEN:
        assert final == arrived[-1].value != NEW
    if refusal_seen:
        assert any(slots[a.slot] and a.value != NEW for a in arrived)


def test_the_common_cases() -> None:
    sr = [True, False]
    assert judge_write(sr, [True, True], [0, 1], False, 0) is Verdict.VERIFIED
    assert judge_write(sr, [True], [0], False, 0) is Verdict.PENDING  # echo or read? unknown
    assert judge_write(sr, [False, False], [0, 1], False, 0) is Verdict.REFUSED
    # A lost PARAM_SET whose read got through: the old value, not a refusal; send it again.
    assert judge_write(sr, [False], [0], False, 0) is Verdict.NOT_TAKEN
    assert judge_write(sr, [False], [0], False, MAX_CONTRADICTIONS) is Verdict.REFUSED
    # ... and the second set pending: not settled yet.
    assert judge_write([*sr, *sr], [False], [0], False, 0) is Verdict.PENDING
    assert not settled([*sr, *sr], [1])
    # After the read alone is sent again, its answer is a read answer.
    assert judge_write([*sr, False], [True, True], [0, 1], False, 0) is Verdict.VERIFIED


def test_late_answers_of_an_earlier_batch_are_not_counted() -> None:
    ledger = Ledger()
    for _ in range(3):  # batch 1: three reads of A; only the first answer arrives in time
        ledger.sent("A")
    ledger.begin(frozenset({"A"}))
    ledger.end()
    ledger.begin(frozenset({"A", "B"}))  # batch 2
    first = ledger.seq + 1
    ledger.sent("B")
    ledger.sent("A")
    assert not ledger.in_step()
    assert ledger.arrived("A") is None  # batch 1's second answer, late
    assert ledger.arrived("B") == first  # batch 2's: the vehicle is past batch 1 ...
    assert ledger.in_step()  # ... so batch 1's third answer was lost
    assert ledger.arrived("A") == first + 1
    assert ledger.arrived("A") is None  # more answers than requests: somebody else's
    ledger.end()


def test_lower_bound_uses_what_the_vehicle_has_handled() -> None:
    job = Job("A", slots=[True, False, False, False], seqs=[10, 11, 20, 30])
    job.lbs.append(job.lower_bound(10, 10))
    assert job.lbs == [0]
    # The next answer of A resolves request 11, but the vehicle is known to be past 25: it
    # can only answer the read sent as request 30.
    assert job.lower_bound(11, 25) == 3
