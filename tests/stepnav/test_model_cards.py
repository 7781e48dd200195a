"""Model cards name no machine's folders and no commit that does not reproduce the model."""

import re
from pathlib import Path

import pytest

from stepnav.checkpoint import card_commit, card_path

ROOT = Path(__file__).resolve().parents[2]
CARDS = sorted(ROOT.glob("checkpoints/*.md")) + sorted(ROOT.glob("results/**/*-sim.md"))
ABSOLUTE = re.compile(r"(?<![\w.])/(work|home|root|tmp|mnt|Users|data)/")


@pytest.mark.parametrize("card", CARDS, ids=lambda p: str(p.relative_to(ROOT)))
def test_shipped_cards_hold_no_machine_paths_nor_dirty_commits(card):
    text = card.read_text()
    assert not ABSOLUTE.search(text), ABSOLUTE.search(text).group(0)
    assert "-dirty" not in text


def test_no_checkpoint_lives_under_results():
    assert not list((ROOT / "results").rglob("*.pt"))


def test_card_paths_and_commits(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert card_path(tmp_path / "data" / "sim") == "data/sim"
    assert card_path("/elsewhere/deep/train/dagger1.pt") == "train/dagger1.pt"
    assert card_path("runs/x.pt") == "runs/x.pt" and card_path(None) == "?"
    assert card_commit("abc123") == ("abc123", "")
    commit, note = card_commit("abc123-dirty")
    assert commit == "abc123" and "uncommitted changes" in note
