"""pyphongcl.variants: canonical flags and the one table of build options."""

from __future__ import annotations

import pytest

from pyphongcl.variants import (PRECISION_OPTIONS, SRC_PIXEL, SRC_TABLE, Variant)


def test_canonical_drops_what_cannot_matter():
    a = Variant(has_point=True, has_specular=False, n_src=SRC_TABLE, ks_src=SRC_PIXEL,
                shininess_int=8, model="blinn-phong")
    b = Variant(has_point=True, has_specular=False)
    assert a.canonical() == b.canonical()
    assert a.build_options() == b.build_options()
    dark = Variant(has_point=False, has_directional=False, energy_conserving=True)
    assert dark.canonical() == Variant(has_diffuse=False, has_specular=False).canonical()


def test_integer_exponent_only_for_constant_small_n():
    assert Variant(has_point=True, shininess_int=4096).canonical().shininess_int == 4096
    assert Variant(has_point=True, shininess_int=4097).canonical().shininess_int is None
    assert Variant(has_point=True, shininess_int=8, n_src=SRC_PIXEL).canonical() \
        .shininess_int is None


def test_build_options_start_with_the_pinned_mode_options():
    for precision, pinned in PRECISION_OPTIONS.items():
        opts = Variant(precision=precision, has_point=True).build_options()
        assert opts[:len(pinned)] == pinned
        assert f"-DPRECISION_{precision.upper()}" in opts
        assert not any("fast-relaxed" in o or "unsafe-math" in o or "finite-math" in o
                       for o in opts)


def test_ids_needed_only_for_tables_or_background():
    assert not Variant(has_point=True).needs_id
    assert Variant(has_point=True, has_background=True).needs_id
    assert Variant(has_point=True, kd_src=SRC_TABLE).needs_id


@pytest.mark.parametrize("field, value", [("precision", "half"), ("model", "ggx")])
def test_unknown_values_are_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        Variant(**{field: value}).canonical()
