"""The patient-key secret: one per installation unless configured, and the only way to a key's hash."""

import stat

import pytest

from app.core.config import Settings
from app.services.patients import PatientKeyError, describe_secret, key_hash, secret_path


def test_an_installation_makes_its_own_secret_once_and_keeps_it_private(tmp_path):
    settings = Settings(data_dir=tmp_path)
    first = key_hash(settings, "MRN 1")
    path = secret_path(settings)
    assert path.is_file() and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert key_hash(settings, " mrn   1 ") == first
    assert key_hash(Settings(data_dir=tmp_path / "other"), "MRN 1") != first      # another installation
    assert str(path) in describe_secret(settings)


def test_a_configured_secret_is_used_instead(tmp_path):
    configured = Settings(data_dir=tmp_path, patient_key_secret="s" * 40)
    assert key_hash(configured, "MRN 1") != key_hash(Settings(data_dir=tmp_path), "MRN 1")
    assert not secret_path(configured).exists() or "LESIONMAP_PATIENT_KEY_SECRET" in describe_secret(configured)
    assert "LESIONMAP_PATIENT_KEY_SECRET" in describe_secret(configured)


@pytest.mark.parametrize("bad", ["", "  ", "x" * 129, 42])
def test_unusable_keys_are_refused_without_quoting_them(tmp_path, bad):
    with pytest.raises(PatientKeyError) as err:
        key_hash(Settings(data_dir=tmp_path), bad)
    assert str(bad) not in str(err.value) or str(bad).strip() == ""
