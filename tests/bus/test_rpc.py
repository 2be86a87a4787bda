"""The reply convention of RPC ports: ``ok``, ``ok <text>`` / ``ok <JSON>``, ``fail <reason>``."""
from __future__ import annotations

import pytest

from r1det.bus import RpcFailed, RpcReply, parse_reply


@pytest.mark.parametrize("line, ok, text", [
    ("ok", True, ""), ("ok bye", True, "bye"), ('ok {"a": 1}', True, '{"a": 1}'),
    ("ok commands:\n  help", True, "commands:\n  help"), ("ok\nx", True, "x"),
    ("fail busy: learning mug", False, "busy: learning mug"), ("fail", False, ""),
    ("okay", False, "okay"), ("failure", False, "failure"), ("", False, ""),
])
def test_replies_split_into_ok_and_text(line, ok, text):
    assert parse_reply(line) == RpcReply(ok, text)


def test_json_of_an_ok_reply_and_errors():
    assert parse_reply('ok {"state": "train"}').json() == {"state": "train"}
    assert parse_reply("ok 0.4").json() == 0.4
    with pytest.raises(RpcFailed, match="^unknown parameter"):
        parse_reply("fail unknown parameter 'x'").json()
    with pytest.raises(ValueError, match="not JSON"):
        parse_reply("ok tracking the blob").json()
    assert parse_reply("fail no").line == "fail no" and parse_reply("ok").line == "ok"
