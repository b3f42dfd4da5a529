"""admm_node.owner_filter: only the publishers the graph attributes to a topic's owner node are
accepted; strangers are counted, unattributed GIDs wait for the graph (pure, no ROS)."""
import pytest

from admm_node.owner_filter import ACCEPT, FOREIGN, PENDING, UNKNOWN_NODE, Owner, OwnerFilter

T = '/module_4/admm'
OWNER = Owner('/module_4', 'roller_node')
G_OWN, G_OWN2, G_X, G_Y = (bytes([k]) * 16 for k in (1, 2, 3, 4))


def _filter(**kw):
    f = OwnerFilter({T: OWNER}, **kw)
    f.update(T, [('/module_4', 'roller_node', G_OWN),
                 ('/', 'intruder', G_X),                        # another node
                 ('/module_5', 'roller_node', G_Y)], now=0.0)   # the owner's name, elsewhere
    return f


def test_owner_gids_are_the_owner_nodes_publishers_only():
    f = _filter()
    assert f.topics[T].gids == {G_OWN}
    assert [f.judge(T, g, 0.1) for g in (G_OWN, G_X, G_Y, G_OWN)] == \
        [ACCEPT, FOREIGN, FOREIGN, ACCEPT]
    st = f.topics[T]
    assert (st.accepted, st.dropped, f.dropped) == (2, 2, 2)
    assert f.foreign_publishers() == {T: {G_X: 1, G_Y: 1}}
    assert f.attributed_elsewhere(T, G_X) and not f.attributed_elsewhere(T, G_OWN)
    assert str(OWNER) == '/module_4/roller_node'
    # a namespace given with a trailing slash names the same node
    f.update(T, [('/module_4/', 'roller_node', G_OWN2)], now=1.0)
    assert f.known(T, G_OWN2) and not f.known(T, G_OWN)


def test_a_restarted_owner_is_pending_until_the_graph_attributes_it():
    """The new GID of a restarted owner is unknown first (PENDING: the caller holds its messages
    back), accepted once the graph lists it under the owner; the old GID is gone."""
    f = _filter(settle_time=1.0)
    assert f.judge(T, G_OWN2, 5.0) == PENDING
    # the graph lists the endpoint before it knows its node: still pending
    f.update(T, [('_NODE_NAMESPACE_UNKNOWN_', UNKNOWN_NODE, G_OWN2)], now=5.1)
    assert f.judge(T, G_OWN2, 5.2) == PENDING
    f.update(T, [('/module_4', 'roller_node', G_OWN2)], now=5.3)
    assert f.judge(T, G_OWN2, 5.3) == ACCEPT
    assert f.judge(T, G_OWN, 5.3) == PENDING      # the old owner GID is no longer listed
    assert f.topics[T].dropped == 0


def test_a_gid_no_node_claims_becomes_foreign_after_the_settle_time():
    f = _filter(settle_time=0.5)
    assert f.judge(T, G_OWN2, 10.0) == PENDING
    assert f.judge(T, G_OWN2, 10.5) == PENDING
    assert f.judge(T, G_OWN2, 10.51) == FOREIGN
    assert f.foreign_publishers()[T] == {G_OWN2: 1}


def test_graph_reads_caused_by_unknown_gids_are_rate_limited():
    f = _filter(refresh_interval=0.05)
    assert not f.wants_refresh(T, 0.04)
    assert f.wants_refresh(T, 0.05)
    f.update(T, [], now=0.05)
    assert not f.wants_refresh(T, 0.06) and f.topics[T].refreshes == 2


def test_bad_configuration_rejected():
    with pytest.raises(ValueError, match='refresh_interval must be a finite number'):
        OwnerFilter({T: OWNER}, refresh_interval=-1.0)
    with pytest.raises(ValueError, match='settle_time must be a finite number'):
        OwnerFilter({T: OWNER}, settle_time=float('nan'))
    with pytest.raises(ValueError, match='is not a fully qualified name'):
        OwnerFilter({'module_4/admm': OWNER})
    with pytest.raises(KeyError, match='not an owned topic'):
        _filter().judge('/module_5/admm', G_OWN, 0.0)
