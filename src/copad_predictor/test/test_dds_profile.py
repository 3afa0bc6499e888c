"""The predictor's Fast DDS large-message profile: applied only where it overrides nothing."""
import xml.etree.ElementTree as ET
from collections import namedtuple

import pytest

from copad_predictor import dds_profile
from copad_predictor.dds_profile import PROFILE, SEGMENT_BYTES, apply_profile, choose_profile

Usage = namedtuple('Usage', 'total used free')


@pytest.fixture
def roomy(monkeypatch):
    monkeypatch.setattr(dds_profile.shutil, 'disk_usage', lambda p: Usage(1 << 34, 0, 1 << 33))


def test_profile_file_is_fast_dds_xml_with_the_segment_the_module_states():
    ns = {'d': 'http://www.eprosima.com'}
    root = ET.parse(PROFILE).getroot()
    shm = [t for t in root.iterfind('.//d:transport_descriptor', ns)
           if t.findtext('d:type', namespaces=ns) == 'SHM']
    assert len(shm) == 1
    assert int(shm[0].findtext('d:segment_size', namespaces=ns)) == SEGMENT_BYTES
    assert int(shm[0].findtext('d:maxMessageSize', namespaces=ns)) <= SEGMENT_BYTES
    part = root.find('.//d:participant', ns)
    assert part.get('is_default_profile') == 'true'
    used = [e.text for e in part.iterfind('.//d:userTransports/d:transport_id', ns)]
    kinds = {t.findtext('d:transport_id', namespaces=ns): t.findtext('d:type', namespaces=ns)
             for t in root.iterfind('.//d:transport_descriptor', ns)}
    assert sorted(kinds[u] for u in used) == ['SHM', 'UDPv4']     # Fast DDS's own pair


def test_applied_by_default_and_reported(roomy, tmp_path):
    env = {}
    assert apply_profile(env).startswith('fastdds_large_messages.xml')
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(PROFILE)
    assert choose_profile({'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}, cwd=tmp_path)[0] == str(PROFILE)


@pytest.mark.parametrize('env, why', [
    ({'COPAD_DDS_PROFILE': 'default'}, 'COPAD_DDS_PROFILE=default'),
    ({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, 'RMW_IMPLEMENTATION=rmw_cyclonedds_cpp'),
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}, 'FASTRTPS_DEFAULT_PROFILES_FILE is set'),
    ({'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}, 'FASTDDS_DEFAULT_PROFILES_FILE is set'),
    ({'FASTDDS_BUILTIN_TRANSPORTS': 'LARGE_DATA'}, 'FASTDDS_BUILTIN_TRANSPORTS is set'),
    ({'COPAD_DDS_PROFILE': '/nonexistent.xml'}, 'not found'),
])
def test_a_user_s_own_configuration_is_left_alone(roomy, tmp_path, env, why):
    before = dict(env)
    path, reason = choose_profile(env, cwd=tmp_path)
    assert path is None and reason.startswith('middleware default') and why in reason
    assert apply_profile(env) == reason and env == before             # nothing set


def test_profile_file_in_the_working_directory_is_left_alone(roomy, tmp_path):
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text('<dds/>')
    path, reason = choose_profile({}, cwd=tmp_path)
    assert path is None and 'working directory' in reason


def test_small_dev_shm_keeps_the_default(monkeypatch, tmp_path):
    monkeypatch.setattr(dds_profile.shutil, 'disk_usage', lambda p: Usage(64 << 20, 30 << 20,
                                                                          34 << 20))
    path, reason = choose_profile({}, cwd=tmp_path)
    assert path is None and '/dev/shm has 34 MB free' in reason
    def missing(p):
        raise FileNotFoundError(2, 'No such file or directory')
    monkeypatch.setattr(dds_profile.shutil, 'disk_usage', missing)
    assert choose_profile({}, cwd=tmp_path)[0] is None


def test_a_user_named_profile_is_used(roomy, tmp_path):
    mine = tmp_path / 'mine.xml'
    mine.write_text('<dds/>')
    assert choose_profile({'COPAD_DDS_PROFILE': str(mine)}, cwd=tmp_path)[0] == str(mine)
