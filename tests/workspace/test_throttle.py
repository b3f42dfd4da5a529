"""truss_util.throttle: one log line per reason and period, numbers masked."""
from truss_util.throttle import ReasonThrottle


def test_same_reason_passes_once_per_period_whatever_its_numbers():
    t = [0.0]
    th = ReasonThrottle(1.0, clock=lambda: t[0])
    assert th('cycle 812 is 40 ahead')
    assert not th('cycle 813 is 41 ahead')               # same reason, other numbers
    assert th('neighbour module_4 silent')               # another reason
    assert not th('neighbour module_7 silent')           # module_4 / module_7: one reason
    t[0] = 0.99
    assert not th('cycle 900 is 2 ahead')
    t[0] = 1.0
    assert th('cycle 901 is 3 ahead')
    assert not th('cycle 902 is 4 ahead')
