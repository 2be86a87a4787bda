"""docs/modules.md's port tables are the modules' ``ports()`` tables: a stale doc fails here."""
from __future__ import annotations

from r1det.tools import portdoc


def test_docs_port_tables_are_generated_from_the_modules():
    text = portdoc.DOC.read_text()
    for kind in ("sim", "camera", "blobber", "gaze", "detector", "manager"):
        assert f"<!-- ports: {kind} -->" in text
    assert portdoc.render(text) == text, "docs/modules.md is stale: run python -m r1det.tools.portdoc"
    assert "| `/blobExtractor/roi:o` | out | Detections | latest |" in text


def test_a_stale_table_is_found_and_rewritten(tmp_path):
    doc = tmp_path / "modules.md"
    doc.write_text("intro\n<!-- ports: blobber -->\n| old | table |\n<!-- /ports -->\nend\n")
    assert portdoc.main(["--check", str(doc)]) == 1
    assert portdoc.main([str(doc)]) == 0
    text = doc.read_text()
    assert "old" not in text and "`/blobExtractor/depth:i` | in | Image | latest | depth32f frames (m)" in text
    assert text.startswith("intro\n") and text.endswith("<!-- /ports -->\nend\n")
    assert portdoc.main(["--check", str(doc)]) == 0
