"""Bit-identity of every scheme's outputs with the code before the Coupling refactor.

The hashes below were computed by tests/nav/reference_outputs.py on the code of commit
b5cff46 (before the Coupling interface, the off-grid GNSS epochs and the integrity
changes), on this machine's numpy/numba (deterministic). Each case runs in a few seconds.
Integrity options that changed defaults since are set in reference_outputs.CASES to
their b5cff46 behaviour, and the inputs from outside harness/nav (emulated sensors, IMU
class, GNSS config, lever arms, the filter's two sensor-side model functions) are frozen
there, so what is checked is the navigation code itself. A change that is meant to move
the numbers (a new model in harness/nav) updates EXPECTED with the script's output and
says so in its commit.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import reference_outputs as ref  # noqa: E402

EXPECTED = {
    'free': {
        'nav': '9e7729a4bb8b7bef',
        'nav_smoothed': 'none',
        'sigma': 'none',
        'sigma_smoothed': 'none',
        'states': 'none',
        'innovations': 'none',
    },
    'loose': {
        'nav': '231accf4fdd78980',
        'nav_smoothed': '6402fc1edd656664',
        'sigma': '99f6b2cb10f4d5e2',
        'sigma_smoothed': 'e70771dc5a08be63',
        'states': 'c872ad8b7d25e56f',
        'innovations': 'a15961d882ee1c41',
    },
    'loose21_gnss': {
        'nav': '855b620693053693',
        'nav_smoothed': '606e415906fc2901',
        'sigma': '0161d29c98dc8b82',
        'sigma_smoothed': '69bb8eb3ff556789',
        'states': '24c4e453da2d8c7e',
        'innovations': '3ca1044df19308a6',
    },
    'tight': {
        'nav': '66e6d129722b3bbb',
        'nav_smoothed': '091a3bebcd90654b',
        'sigma': '3b8739de6f9c29b1',
        'sigma_smoothed': '2937e6d4d831c0d0',
        'states': '38c47a1402277748',
        'innovations': 'f595840ddbaf6a9c',
    },
    'tight_nodoppler': {
        'nav': 'f2c108c46be2b868',
        'nav_smoothed': '5f95ef664490bd88',
        'sigma': '5f94ee1e895eaf8c',
        'sigma_smoothed': '445b7a97eb7c7e88',
        'states': 'b687ace3acf5d64b',
        'innovations': 'b63f2b386b574446',
    },
    'loose_ground': {
        'nav': 'bdad53e76367424a',
        'nav_smoothed': '2c49c3414a8c8695',
        'sigma': '997638e69d192688',
        'sigma_smoothed': 'a6128276fd023412',
        'states': '66f590a2b8540fa3',
        'innovations': '78cd5d874158581d',
    },
    'tight_ground': {
        'nav': '76a2f2185437b16d',
        'nav_smoothed': '7eaca8904d08f4b8',
        'sigma': 'a58a538dc860399d',
        'sigma_smoothed': '4f7ba9595b39198c',
        'states': '0d8f14205cd2b1d2',
        'innovations': '9cb6df22b4770421',
    },
}


@pytest.mark.parametrize("case", [c[0] for c in ref.CASES])
def test_outputs_are_bit_identical_to_the_reference(case):
    assert ref.case_hashes(case) == EXPECTED[case]
