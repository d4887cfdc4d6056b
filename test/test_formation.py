"""The formation model: the schema, its refusals, the presets and the generator."""

import math
import os

from cfc_core.formation import build_formation, generate_formation, load_formation
import pytest
import yaml

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')
PRESETS = sorted(name[:-5] for name in os.listdir(os.path.join(CONFIG, 'formations'))
                 if name.endswith('.yaml'))


def preset(name):
    return load_formation(os.path.join(CONFIG, 'formations', name + '.yaml'))


def edge_map(formation):
    return {frozenset((e.a, e.b)): e for e in formation.edges}


def test_every_preset_loads_and_the_seed_ones_are_there():
    for name in ('wedge3', 'wedge5', 'vee3', 'vee5', *(f'prelim{i}' for i in range(1, 9))):
        assert name in PRESETS
    for name in PRESETS:
        assert preset(name).name == name


@pytest.mark.parametrize('name, k, k_t', [('wedge3', 1.0, 3.0), ('wedge5', 1.0, 3.0),
                                          ('vee3', 2.0, 6.0), ('vee5', 2.0, 6.0)])
def test_seed_presets_have_table_5_2_and_5_3_constants(name, k, k_t):
    formation = preset(name)
    assert {e.spring_constant for e in formation.edges} == {k}
    assert {e.damping for e in formation.edges} == {0.2}
    assert {s.constant for s in formation.torsional_springs} == {k_t}
    behind = all(x < 0 for n, (x, _) in formation.positions.items() if n != 'leader')
    assert behind == name.startswith('wedge')


def test_five_robot_graph_is_table_5_2():
    pairs = [frozenset(p) for p in (('f1', 'leader'), ('f2', 'leader'), ('f1', 'f2'),
                                    ('f1', 'f3'), ('f2', 'f4'), ('f3', 'f4'))]
    for name in ('wedge5', 'vee5'):
        formation = preset(name)
        assert [frozenset((e.a, e.b)) for e in formation.edges] == pairs
        springs = {(s.follower, s.reference) for s in formation.torsional_springs}
        assert springs == {('f1', 'leader'), ('f2', 'leader'), ('f3', 'f1'), ('f4', 'f2')}
        # f3 and f4 on the rays of f1 and f2 at twice the follow distance.
        assert formation.positions['f3'] == pytest.approx(
            tuple(2 * v for v in formation.positions['f1']))


@pytest.mark.parametrize('test, k12, k1l, k2l, k_t, c', [
    (1, 1, 1, 1, 0, 0), (2, 2, 1, 1, 0, 0), (3, 2, 1, 1, 3, 0), (4, 3, 1, 3, 0, 0),
    (5, 1, 1, 1, 0, 0.2), (6, 1, 1, 1, 0, 0.4), (7, 1, 1, 1, 3, 0.4), (8, 3, 1, 3, 3, 0.2)])
def test_preliminary_presets_are_tables_4_1_and_4_2(test, k12, k1l, k2l, k_t, c):
    formation = preset(f'prelim{test}')
    edges = edge_map(formation)
    assert edges[frozenset(('f1', 'f2'))].spring_constant == k12
    assert edges[frozenset(('f1', 'leader'))].spring_constant == k1l
    assert edges[frozenset(('f2', 'leader'))].spring_constant == k2l
    assert {e.damping for e in formation.edges} == {c}
    assert {s.constant for s in formation.torsional_springs} == {k_t}


def test_desired_lengths_come_from_the_positions_unless_given():
    formation = preset('wedge3')
    edges = edge_map(formation)
    assert edges[frozenset(('f1', 'leader'))].desired_length == pytest.approx(5.0)
    assert edges[frozenset(('f1', 'f2'))].desired_length == pytest.approx(5.0)
    document = generate_formation('wedge', 3)
    document['edges'][2]['desired_length'] = 6.5
    assert build_formation(document).edges[2].desired_length == 6.5


@pytest.mark.parametrize('count', [2, 3, 4, 5, 10, 20, 51])
@pytest.mark.parametrize('shape', ['wedge', 'vee'])
def test_generator_any_size(shape, count):
    formation = build_formation(generate_formation(shape, count))
    assert len(formation.vehicles) == count
    assert len(formation.torsional_springs) == count - 1
    assert len(formation.edges) == (count - 1) + (count - 1) // 2
    separations = [math.dist(p, q) for i, p in enumerate(formation.positions.values())
                   for q in list(formation.positions.values())[i + 1:]]
    assert min(separations) == pytest.approx(5.0)


def test_without_damping_zeroes_only_the_dampers():
    formation = preset('wedge5').without_damping()
    assert {e.damping for e in formation.edges} == {0.0}
    assert {e.spring_constant for e in formation.edges} == {1.0}


def base():
    return yaml.safe_load(open(os.path.join(CONFIG, 'formations', 'wedge3.yaml')))


def mutate(change):
    document = base()
    change(document)
    return document


@pytest.mark.parametrize('change, message', [
    (lambda d: d.update(edgs=[]), "unknown key 'edgs' \\(did you mean 'edges'\\?\\)"),
    (lambda d: d['edges'][0].update(kk=1.0), r"edges\[1\]: unknown key 'kk'"),
    (lambda d: d['edges'][0].update(vehicles=['f1', 'f7']), "unknown vehicle 'f7'"),
    (lambda d: d['edges'].append({'vehicles': ['leader', 'f1'], 'k': 1.0}),
     r'edges\[4\]: duplicate edge leader-f1 \(also edges\[1\]\)'),
    (lambda d: d['edges'][1].update(k=-1.0),
     r'edges\[2\].k must be a finite number in \[0, 10000\], not -1.0'),
    (lambda d: d['edges'][1].update(c=math.nan),
     r'edges\[2\].c must be a finite number in \[0, 10000\], not nan'),
    (lambda d: d['edges'][1].update(k=math.inf),
     r'edges\[2\].k must be a finite number in \[0, 10000\], not inf'),
    (lambda d: d['edges'][1].update(k='stiff'),
     r"edges\[2\].k must be a finite number in \[0, 10000\], not 'stiff'"),
    (lambda d: d['edges'][0].update(desired_length=0.0),
     'desired_length must be a finite number > 0, not 0.0'),
    (lambda d: d['torsional_springs'][0].update(k_t=-3.0),
     r'k_t must be a finite number in \[0, 10000\], not -3.0'),
    (lambda d: d['positions'].update(f3=[-9.0, 0.0]), "follower 'f3' has no edge"),
    (lambda d: d['positions'].update(f3=[-9.0, 0.0], f4=[-12.0, 0.0]) or d['edges'].append(
        {'vehicles': ['f3', 'f4'], 'k': 1.0}), "'f3' is not connected to the leader"),
    (lambda d: d['torsional_springs'].append({'follower': 'f1', 'reference': 'f2', 'k_t': 1.0})
     or d['torsional_springs'].append({'follower': 'f1', 'reference': 'f2', 'k_t': 1.0}),
     r'duplicate torsional spring f1->f2'),
    (lambda d: d['edges'].pop(2) and d['torsional_springs'].append(
        {'follower': 'f1', 'reference': 'f2', 'k_t': 1.0}), 'no edge f1-f2'),
    (lambda d: d['positions'].update(leader=[1.0, 0.0]), r'positions.leader must be \[0, 0\]'),
    (lambda d: d['positions'].update(f2=[-4.330127, 2.5]), 'same place as f1'),
    (lambda d: d.pop('leader'), "missing key 'leader'"),
    (lambda d: d['positions'].update({'f-3': [1.0, 1.0]}), 'a vehicle name must be'),
])
def test_bad_formations_are_refused_in_one_line(change, message):
    with pytest.raises(ValueError, match=message) as error:
        build_formation(mutate(change), source='bad.yaml')
    assert str(error.value).startswith('bad.yaml: ')
    assert '\n' not in str(error.value)


def test_duplicate_vehicle_name_in_a_file_is_refused(tmp_path):
    text = open(os.path.join(CONFIG, 'formations', 'wedge3.yaml')).read()
    text = text.replace('  f2: [', '  f1: [', 1)
    path = tmp_path / 'dup.yaml'
    path.write_text(text)
    with pytest.raises(ValueError, match=r"dup.yaml: duplicate key 'f1' \(line \d+\)"):
        load_formation(str(path))


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ValueError, match='nowhere.yaml: cannot read'):
        load_formation(str(tmp_path / 'nowhere.yaml'))
    path = tmp_path / 'broken.yaml'
    path.write_text('leader: leader\npositions: {f1: [1, 2]\n')
    with pytest.raises(ValueError, match=r'broken.yaml: malformed YAML \(line \d+\)'):
        load_formation(str(path))


def test_an_edge_constant_is_named_either_way_round():
    from cfc_core.formation import other_order
    wedge = preset('wedge3')
    assert other_order('formation.f1-leader.k') == 'formation.leader-f1.k'
    assert other_order('formation.leader-f1.c') == 'formation.f1-leader.c'
    for name in ('formation.f1-leader.k_t', 'controller.force_gain', 'formation.f1.k',
                 'formation.a-b-c.k'):
        assert other_order(name) is None, name  # a torsional spring has a direction
    one = wedge.with_constants({'formation.f1-leader.k': 3.0, 'formation.leader-f2.c': 0.5})
    other = wedge.with_constants({'formation.leader-f1.k': 3.0, 'formation.f2-leader.c': 0.5})
    assert one == other != wedge
    edge = {frozenset((e.a, e.b)): e for e in one.edges}
    assert edge[frozenset(('f1', 'leader'))].spring_constant == 3.0
    assert edge[frozenset(('f2', 'leader'))].damping == 0.5
    with pytest.raises(ValueError, match='formation.leader-f1.k_t: not a constant'):
        wedge.with_constants({'formation.leader-f1.k_t': 1.0})
