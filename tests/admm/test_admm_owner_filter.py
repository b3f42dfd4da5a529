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


# -- several owners, and the publisher parameters ------------------------------------------------
TASK = '/lab/planner/task'
PLANNER, BACKUP = Owner('/lab', 'truss_planner'), Owner('/ops', 'backup_planner')
G_P, G_B, G_S = (bytes([k]) * 16 for k in (11, 12, 13))


def test_a_topic_with_several_owners_accepts_each_of_them_only():
    f = OwnerFilter({TASK: (PLANNER, BACKUP)})
    f.update(TASK, [('/lab', 'truss_planner', G_P), ('/ops/', 'backup_planner', G_B),
                    ('/lab', 'intruder', G_S),
                    ('/', 'truss_planner', G_Y)], now=0.0)        # the planner's name elsewhere
    assert f.topics[TASK].gids == {G_P, G_B}
    assert [f.judge(TASK, g, 0.1) for g in (G_P, G_B, G_S, G_Y)] == \
        [ACCEPT, ACCEPT, FOREIGN, FOREIGN]
    assert f.node_of(TASK, G_S) == '/lab/intruder' and f.node_of(TASK, G_Y) == '/truss_planner'
    assert f.node_of(TASK, G_P) is None
    assert f.topics[TASK].owner_text == 'any of /lab/truss_planner, /ops/backup_planner'
    # a second filtered topic, added later, and removed again
    f.add_topic(T, OWNER)
    assert f.topics[T].owner_text == '/module_4/roller_node'
    f.remove_topic(T)
    assert list(f.topics) == [TASK] and f.dropped == 2


def test_allowed_publishers_resolve_relative_names_in_the_collective_namespace():
    from admm_node.owner_filter import allowed_publishers, node_owner
    assert allowed_publishers(['truss_planner'], '/', 'command_publishers') == \
        (Owner('/', 'truss_planner'),)
    assert allowed_publishers(['truss_planner', 'ops/backup_planner', '/site/teleop_keyboard',
                               'truss_planner'], '/lab/', 'command_publishers') == \
        (Owner('/lab', 'truss_planner'), Owner('/lab/ops', 'backup_planner'),
         Owner('/site', 'teleop_keyboard'))
    assert allowed_publishers(['*'], '/lab', 'teleop_publishers') is None      # anyone
    assert str(node_owner('/_a1/B_2')) == '/_a1/B_2'


@pytest.mark.parametrize('values, match', [
    ([], r"parameter teleop_publishers: empty; give node names, or \['\*'\]"),
    (['*', 'teleop_keyboard'], "parameter teleop_publishers: '\\*' accepts every publisher and "
                               'cannot be combined with node names'),
    ('teleop_keyboard', 'parameter teleop_publishers: expected a list of node names'),
    ([3], 'parameter teleop_publishers: expected a list of node names'),
    ([''], "parameter teleop_publishers: '': empty"),
    (['9lives'], "parameter teleop_publishers: '9lives': not a valid ROS 2 node name"),
    (['teleop-keys'], "'teleop-keys': not a valid ROS 2 node name"),
    (['lab//teleop'], r"'lab//teleop': not a valid ROS 2 node name \(''"),
    (['/lab/'], "'/lab/': not a valid ROS 2 node name"),
    (['~/teleop'], r"'~/teleop': not a valid ROS 2 node name \('~'"),
    (['/2nd/teleop'], r"'/2nd/teleop': not a valid ROS 2 node name \('2nd'"),
    (['/'], "'/': not a valid ROS 2 node name"),
])
def test_bad_publisher_lists_are_rejected_naming_the_parameter(values, match):
    from admm_node.owner_filter import allowed_publishers
    with pytest.raises(ValueError, match=match):
        allowed_publishers(values, '/', 'teleop_publishers')


def test_an_owned_topic_needs_an_owner_and_is_added_once():
    with pytest.raises(ValueError, match='at least one owner node'):
        OwnerFilter({TASK: ()})
    f = OwnerFilter({TASK: PLANNER})
    with pytest.raises(ValueError, match='filtered already'):
        f.add_topic(TASK, BACKUP)
    with pytest.raises(KeyError, match='not an owned topic'):
        f.remove_topic(T)
