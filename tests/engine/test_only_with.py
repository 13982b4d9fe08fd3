"""engine.jit.only_with: a kernel function's body exists only in the variants compiled for its feature."""

from numba import literally, njit

from engine.jit import only_with

BIT = 4


@only_with(BIT, absent=-1.0)
@njit(inline="always")
def _scaled(x, features):
    return 2.0 * x


@njit
def _unguarded(features, x):
    """Calls _scaled without the feature test its real callers make, to show which body a variant got."""
    literally(features)
    return _scaled(x, features)


@njit
def _runtime(features, x):
    """features as a plain int64 (no literal): the variant must keep the function."""
    return _scaled(x, features)


@njit
def _guarded(features, x):
    literally(features)
    if features & BIT:
        return _scaled(x, features)
    return x


def test_a_literal_feature_set_without_the_bit_gets_the_absent_value():
    assert _unguarded(0, 3.0) == -1.0
    assert _unguarded(0b1011, 3.0) == -1.0  # other bits set (1, 2, 8), not this one


def test_a_literal_feature_set_with_the_bit_gets_the_function():
    assert _unguarded(BIT, 3.0) == 6.0
    assert _unguarded(BIT | 1 | 64, 3.0) == 6.0


def test_a_guarded_call_gives_the_same_numbers_either_way():
    assert _guarded(BIT, 3.0) == 6.0
    assert _guarded(0, 3.0) == 3.0


def test_non_literal_features_and_python_callers_get_the_function():
    assert _runtime(0, 3.0) == 6.0
    assert _scaled(3.0, 0) == 6.0
    assert _scaled.__name__ == "_scaled"
