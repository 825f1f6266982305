import hashlib

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from link.mavlink.signing import SignatureChecker, enable_outgoing, key_from_text, signing_timestamp

KEY = hashlib.sha256(b"sesame").digest()


class _Sink:
    def write(self, data):
        pass


def encoder(key=None, sysid=255, link_id=0, timestamp=None):
    mav = mavlink.MAVLink(_Sink(), srcSystem=sysid, srcComponent=190)
    if key is not None:
        enable_outgoing(mav, key, link_id, timestamp)
    return mav


def parsed(mav, msg):
    raw = msg.pack(mav)
    parser = mavlink.MAVLink(_Sink())
    out = parser.parse_buffer(raw)
    assert out and len(out) == 1
    return out[0]


def arm(mav):
    return parsed(mav, mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))


def test_key_from_passphrase_is_sha256_like_mavproxy_and_hex_is_taken_as_is():
    assert key_from_text("sesame") == KEY
    assert key_from_text(KEY.hex()) == KEY
    with pytest.raises(ValueError):
        key_from_text("  ")


def test_signed_with_the_key_is_accepted_and_unsigned_or_wrong_key_rejected():
    checker = SignatureChecker(KEY)
    assert checker.check(arm(encoder(KEY))) is None
    assert checker.check(arm(encoder(None))) == "unsigned"
    assert checker.check(arm(encoder(hashlib.sha256(b"other").digest()))) == "bad_signature"
    assert checker.rejected_total == 2 and checker.accepted == 1


def test_unsigned_heartbeat_is_allowed_by_the_read_only_list():
    mav = encoder(None)
    hb = parsed(mav, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    assert SignatureChecker(KEY).check(hb) is None


def test_replayed_frame_is_rejected():
    checker = SignatureChecker(KEY)
    msg = arm(encoder(KEY))
    assert checker.check(msg) is None
    assert checker.check(msg) == "replay"


def test_forged_future_timestamp_does_not_lock_out_the_real_sender():
    checker = SignatureChecker(KEY)
    real = encoder(KEY)
    assert checker.check(arm(real)) is None
    forger = encoder(hashlib.sha256(b"attacker").digest(), timestamp=signing_timestamp() + 10**12)
    assert checker.check(arm(forger)) == "bad_signature"
    # pymavlink's own check would now refuse the real sender's next frame as "old timestamp"
    assert checker.check(arm(real)) is None


def test_garbage_with_the_signed_flag_does_not_poison_the_stream():
    checker = SignatureChecker(KEY)
    real = encoder(KEY)
    assert checker.check(arm(real)) is None
    raw = bytearray(arm(real).get_msgbuf())
    raw[-12:-6] = (2**47).to_bytes(6, "little")  # huge timestamp, signature now wrong
    forged = mavlink.MAVLink(_Sink()).parse_buffer(bytes(raw))[0]
    assert checker.check(forged) == "bad_signature"
    assert checker.check(arm(real)) is None


def test_new_stream_far_in_the_past_is_refused():
    checker = SignatureChecker(KEY)
    old = encoder(KEY, timestamp=signing_timestamp() - 10 * 60 * 100_000)
    assert checker.check(arm(old)) == "stale_stream"
