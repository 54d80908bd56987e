"""ctr_common.config.config_file: the installed file, the one beside the sources without an install, a clear error."""
from __future__ import annotations

import os

import pytest
import yaml

from ctr_common.config import config_file


def test_finds_an_installed_packages_file():
    path = config_file("ctr_control", "controller.yaml")
    assert os.path.isfile(path) and path.endswith(os.path.join("ctr_control", "config", "controller.yaml"))
    with open(path, encoding="utf-8") as fh:
        assert isinstance(yaml.safe_load(fh), dict)


def test_falls_back_to_the_sources_without_an_install(tmp_path, monkeypatch):
    pkg = tmp_path / "ctr_fakepkg"
    (pkg / "ctr_fakepkg").mkdir(parents=True)
    (pkg / "ctr_fakepkg" / "__init__.py").write_text("")
    (pkg / "config").mkdir()
    (pkg / "config" / "x.yaml").write_text("a: 1\n")
    monkeypatch.syspath_prepend(str(pkg))
    assert config_file("ctr_fakepkg", "x.yaml") == str(pkg / "config" / "x.yaml")


def test_a_missing_file_names_where_it_looked():
    with pytest.raises(FileNotFoundError, match=r"ctr_control's config/nope.yaml not found \(looked at: .*nope.yaml"):
        config_file("ctr_control", "nope.yaml")
    with pytest.raises(FileNotFoundError, match="neither installed nor importable"):
        config_file("ctr_no_such_package", "x.yaml")
