"""The fleet's messages (protocol/fleet.py): they round-trip through the codec, and a malformed one
is refused with a ProtocolError that names the problem."""

import json

import pytest

from protocol import ProtocolError, decode, encode
from protocol.fleet import FleetObservation, FleetProgress, FleetRow, Grant, TransitionBatch, Weights


def obs(local: int, length: int = 3) -> FleetObservation:
    return FleetObservation(local=local, episode=1, step=local, d_l=1.0, d_c=0.5, d_r=2.0, encoding="jpeg",
                            length=length)


def row(s: int, s2: int, aggregated: bool = False) -> FleetRow:
    return FleetRow(s=s, action=0, reward=0.25, s2=s2, terminal=False, expert=False, aggregated=aggregated,
                    episode=1, step=s2)


def batch(**over) -> TransitionBatch:
    base = dict(session="fleet", actor="a1", run="r1", learner_run="L1", seq=3, vehicles=2,
                observations=[obs(1, 3), obs(2, 2)], rows=[row(1, 2), row(1, 2, aggregated=True)],
                blobs={"frames": b"abcde"})
    return TransitionBatch(**{**base, **over})


def test_a_batch_round_trips_with_its_frames_cut_by_length():
    b = decode(*encode(batch()), TransitionBatch)
    assert b.frames() == [b"abc", b"de"]
    assert b.data_points == 1  # the aggregated row is no data point
    assert [r.s2 for r in b.rows] == [2, 2] and b.learner_run == "L1"


def test_weights_and_progress_round_trip():
    w = decode(*encode(Weights(session="fleet", learner_run="L1", updates=7, learner={"input_size": 84},
                               config={"session": "fleet"}, blobs={"tensors": b"\x00" * 10})), Weights)
    assert (w.updates, w.blobs["tensors"], w.learner) == (7, b"\x00" * 10, {"input_size": 84})
    p = decode(*encode(FleetProgress(session="fleet", learner_run="L1", phase="online", updates=12, n_expert_done=10,
                                     n_online_done=2, grants={"a1": Grant(run="r1", allowed=4, ingested=2)})))
    assert p.grants["a1"].allowed == 4


def tampered(mutate) -> tuple[bytes, bytes]:
    payload, att = encode(batch())
    header = json.loads(att)
    payload = mutate(header, payload)
    return payload, json.dumps(header).encode()


@pytest.mark.parametrize("mutate, reason, words", [
    (lambda h, p: (h.update(parts=[]), b"")[1], "parts", "has no ['frames'] part"),
    (lambda h, p: (h["parts"][0].update(encoding="jpeg"), p)[1], "parts", "are not raw bytes"),
    (lambda h, p: (h["parts"][0].update(name="frame"), p)[1], "parts", "unknown name 'frame'"),
    (lambda h, p: p[:-1], "parts", "add up past the payload"),
    (lambda h, p: (h["body"]["rows"][0].update(action=7), p)[1], "value", "rows.0.action"),
    (lambda h, p: (h["body"]["observations"][1].update(local=1), p)[1], "value", "a local id appears twice"),
    (lambda h, p: (h["body"].update(actor="a/b"), p)[1], "value", "TransitionBatch.actor"),
    (lambda h, p: (h["body"]["observations"][0].update(encoding="png"), p)[1], "value", "encoding"),
])
def test_a_malformed_batch_is_refused_by_name(mutate, reason, words):
    with pytest.raises(ProtocolError) as e:
        decode(*tampered(mutate), TransitionBatch)
    assert e.value.reason == reason and words in str(e.value)


def test_frames_that_do_not_add_up_are_named():
    b = decode(*encode(batch(blobs={"frames": b"abcdef"})), TransitionBatch)
    with pytest.raises(ValueError, match="frames part has 6 bytes, the observations' lengths add up to 5"):
        b.frames()


def test_a_blob_message_without_its_part_cannot_be_encoded():
    with pytest.raises(ValueError, match=r"needs its \['tensors'\] part"):
        encode(Weights(session="fleet", learner_run="L1", updates=0, learner={}, config={}))
