"""``ttclab.provenance``: the source digest follows exactly the files it covers."""

from __future__ import annotations

import pytest

from ttclab.provenance import source_digest


def test_source_digest_follows_the_covered_files(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "depth" / "sub").mkdir(parents=True)
    (pkg / "depth" / "a.py").write_text("x = 1\n")
    (pkg / "depth" / "sub" / "b.py").write_text("y = 2\n")
    (pkg / "depth" / "notes.txt").write_text("not code\n")
    (pkg / "geometry.py").write_text("z = 3\n")
    (pkg / "other.py").write_text("w = 4\n")

    def digest(*parts, tag):  # a new tag per state: the digest is memoised per (parts, root)
        root = tmp_path / tag
        if not root.exists():
            import shutil

            shutil.copytree(pkg, root)
        return source_digest(*parts, root=root)

    base = digest("depth", "geometry.py", tag="s0")
    assert len(base) == 12 and base == digest("geometry.py", "depth", tag="s0b")  # order of parts: none
    (pkg / "other.py").write_text("w = 5\n")  # not covered
    (pkg / "depth" / "notes.txt").write_text("edited\n")  # not a Python file
    assert digest("depth", "geometry.py", tag="s1") == base
    (pkg / "depth" / "sub" / "b.py").write_text("y = 2  # a comment is an edit too\n")  # nested: covered
    changed = digest("depth", "geometry.py", tag="s2")
    assert changed != base
    assert digest(tag="s2") != digest("depth", "geometry.py", tag="s2")  # no parts: the whole package
    (pkg / "depth" / "sub" / "b.py").rename(pkg / "depth" / "sub" / "c.py")  # a renamed file
    assert digest("depth", "geometry.py", tag="s3") not in (base, changed)
    with pytest.raises(ValueError, match="neither a file nor a folder"):
        source_digest("missing", root=pkg)


def test_the_package_digest_is_stable_within_a_process():
    assert source_digest() == source_digest() and len(source_digest("depth", "data")) == 12
