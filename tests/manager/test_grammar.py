"""The grammar: every sentence form of the original application, short forms, case and punctuation,
multi-word labels, unknown sentences, and bad grammar files."""
from __future__ import annotations

import pytest

from r1det.manager.grammar import Grammar, compile_pattern, humanise, label_from_words, normalise

G = Grammar.load()

SENTENCES = [
    ("have a look at this mug", "train", {"label": "mug"}),
    ("Have a look at this red mug!", "train", {"label": "red_mug"}),
    ("have a look at the mug 3", "train", {"label": "mug_3"}),
    ("train mug_3", "train", {"label": "mug_3"}),
    ("train the sprayer", "train", {"label": "sprayer"}),
    ("forget the mug", "forget", {"label": "mug"}),
    ("forget mug 3", "forget", {"label": "mug_3"}),
    ("Forget all objects.", "forget_all", {}),
    ("forget all", "forget_all", {}),
    ("explore the table", "explore", {}),
    ("stop refinement", "stop_refinement", {}),
    ("what is this?", "what_is_this", {}),
    ("What's this", "what_is_this", {}),
    ("where is the mug?", "where_is", {"label": "mug"}),
    ("where is the soda can", "where_is", {"label": "soda_can"}),
    ("look at the cup_0", "look_at", {"label": "cup_0"}),
    ("look at this book", "look_at", {"label": "book"}),
    ("LOOK AROUND", "look_around", {}),
    ("return to home position", "go_home", {}),
    ("return to the home position", "go_home", {}),
    ("see you soon!", "goodbye", {}),
    ("Let me select one object", "annotate_select", {}),
    ("it is a mug", "annotate_label", {"label": "mug"}),
    ("It's the soda can", "annotate_label", {"label": "soda_can"}),
    ("add one object", "annotate_add", {}),
    ("delete it", "annotate_delete", {}),
    ("annotation completed!", "annotate_done", {}),
]


@pytest.mark.parametrize("sentence,event,slots", SENTENCES)
def test_every_sentence_form_maps_to_its_event(sentence, event, slots):
    cmd = G.parse(sentence)
    assert cmd is not None, sentence
    assert (cmd.event, cmd.slots) == (event, slots)
    assert cmd.sentence == sentence


def test_every_rule_of_the_file_is_exercised():
    assert {e for _, e, _ in SENTENCES} == set(G.events)


@pytest.mark.parametrize("sentence", ["", "   ", "?!", "have a look", "forget", "where is", "look at",
                                      "hello robot", "train", "have a look at this",
                                      "forget the", "where is that"])
def test_unknown_or_incomplete_sentences_are_not_understood(sentence):
    assert G.parse(sentence) is None


def test_not_understood_reply_lists_every_form():
    text = G.not_understood("  make coffee ")
    assert text.startswith("I did not understand 'make coffee'. I understand: ")
    for form in G.forms():
        assert form in text
    assert "what is this" in text and "have a look at this <object>" in text


def test_normalise_and_labels():
    assert normalise("What's THIS?!") == "whats this"
    assert normalise("  mug-3,  please ") == "mug 3 please"
    assert label_from_words("the red mug") == "red_mug"
    assert label_from_words("mug 3") == "mug_3" == label_from_words("mug_3")
    assert label_from_words("this") == "" and label_from_words("the the cup") == "cup"
    assert humanise("red_mug") == "red mug"


def test_bad_grammar_data_is_rejected():
    with pytest.raises(ValueError, match="non-empty"):
        Grammar.from_dict({})
    with pytest.raises(ValueError, match="event and patterns"):
        Grammar.from_dict({"rule": [{"event": "x"}]})
    with pytest.raises(ValueError, match="no patterns"):
        Grammar.from_dict({"rule": [{"event": "x", "patterns": []}]})
    with pytest.raises(ValueError, match="twice"):
        compile_pattern("put {label} on {label}")
    with pytest.raises(ValueError, match="whole word"):
        compile_pattern("forget {label}s")
    with pytest.raises(ValueError, match="empty"):
        compile_pattern("?!")


def test_rule_order_decides_overlaps():
    g = Grammar.from_dict({"rule": [{"event": "some", "patterns": ["forget {label}"]},
                                    {"event": "all", "patterns": ["forget all"]}]})
    assert g.parse("forget all").event == "some"  # first match wins; the shipped file lists "all" first
    assert G.parse("forget all").event == "forget_all"
