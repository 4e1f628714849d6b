"""Signing is on by default for the lab: `tailbot flash` provisions the lab key over USB, `tailbot run`
uses it; both say so when there is no key."""

from __future__ import annotations

import stat

from groundstation.cli import main


def _flash(tmp_path, *extra):
    bundle = tmp_path / "bundle"
    rc = main(["flash", "--port", "/dev/null", "--id", "3", "--dry-run", "--bundle", str(bundle), *extra])
    return rc, bundle


def test_flash_provisions_the_default_key(tmp_path, monkeypatch, capsys):
    from groundstation.commands import flash

    monkeypatch.setenv("HOME", str(tmp_path))
    assert main(["keys", "new"]) == 0
    seen = {}
    real = flash.build_bundle

    def spy(*a, **kw):
        b = real(*a, **kw)
        f = b.source("data/signing.key")
        seen.update(path=f, mode=stat.S_IMODE(f.stat().st_mode), text=f.read_text().strip())
        return b

    monkeypatch.setattr(flash, "build_bundle", spy)
    rc, bundle = _flash(tmp_path)
    assert rc == 0
    home_key = (tmp_path / ".config" / "tailbot" / "signing.key").read_text().strip()
    assert seen["text"] == home_key and seen["mode"] == 0o600
    # issue 21: the key's copy lives in a private temp dir, removed when flash returns, never in the bundle
    assert not seen["path"].exists() and not list(bundle.rglob("signing.key"))
    assert "signing.key" in capsys.readouterr().out          # listed in the dry-run bundle


def test_flash_without_key_warns_and_no_key_skips(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HOME", str(tmp_path))
    rc, bundle = _flash(tmp_path)
    assert rc == 0 and not list(bundle.rglob("signing.key"))
    assert "no signing key" in capsys.readouterr().err
    rc = main(["flash", "--port", "/dev/null", "--dry-run", "--key-file", str(tmp_path / "missing.key")])
    err = capsys.readouterr().err
    assert rc == 2 and "does not exist" in err


def test_run_says_when_links_are_unsigned(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HOME", str(tmp_path))
    (tmp_path / "none").mkdir()                      # an existing but empty image folder: the camera fails
    rc = main(["run", "paper_fig3_9", "--link", "r1=tcp:127.0.0.1:9", "--source", str(tmp_path / "none")])
    err = capsys.readouterr().err
    assert rc == 1 and "links are unsigned" in err
