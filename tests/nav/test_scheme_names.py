"""The light copy of the scheme names equals the coupling table (harness/nav/scheme_names.py)."""
import pytest

from harness.nav.coupling import COUPLINGS, coupling_class
from harness.nav.scheme_names import SCHEME_NAMES, UNFILTERED_SCHEMES, check_scheme_name


def test_scheme_names_equal_the_coupling_table():
    assert SCHEME_NAMES == tuple(COUPLINGS)
    assert UNFILTERED_SCHEMES == tuple(n for n, cls in COUPLINGS.items() if not cls.filtered)


@pytest.mark.parametrize("bad", ["nope", "", 3, None])
def test_check_scheme_name_raises_what_coupling_class_raises(bad):
    with pytest.raises(ValueError) as light:
        check_scheme_name(bad)
    with pytest.raises(ValueError) as full:
        coupling_class(bad)
    assert str(light.value) == str(full.value)


def test_check_scheme_name_passes_every_scheme():
    assert [check_scheme_name(s) for s in COUPLINGS] == list(COUPLINGS)
