"""ctr_common.dds: which Fast DDS profile a process gets, and what the profile files say."""
import xml.etree.ElementTree as ET

import pytest

from ctr_common import dds

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_localhost_gets_the_loopback_udp_profile():
    for env in ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "localhost"},
                {"ROS_LOCALHOST_ONLY": "1"}):
        path, _ = dds.choose_profile(env)
        assert path == dds.LOCALHOST_PROFILE, env


def test_beyond_this_host_gets_udp_on_every_interface():
    for env in ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}, {}):
        assert dds.choose_profile(env)[0] == dds.NETWORK_PROFILE, env


def test_a_users_profile_wins_and_ours_is_chosen_again(tmp_path):
    mine = tmp_path / "mine.xml"
    mine.write_text("<profiles/>")
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", dds.FASTDDS_ENV: str(mine)}
    assert dds.configure(env).startswith(f"Fast DDS profile {mine}") and env[dds.FASTDDS_ENV] == str(mine)
    # a parent across hosts passed ours down; this child discovers on LOCALHOST: the loopback one
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", dds.FASTDDS_ENV: str(dds.NETWORK_PROFILE)}
    dds.configure(env)
    assert env[dds.FASTDDS_ENV] == str(dds.LOCALHOST_PROFILE)


def test_opt_out_other_rmw_and_explicit_file(tmp_path):
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", dds.CHOICE_ENV: "none"}
    assert "default transports" in dds.configure(env) and dds.FASTDDS_ENV not in env
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert "not Fast DDS" in dds.configure(env) and dds.FASTDDS_ENV not in env
    f = tmp_path / "p.xml"
    f.write_text("<profiles/>")
    env = {dds.CHOICE_ENV: str(f)}
    dds.configure(env)
    assert env[dds.FASTDDS_ENV] == str(f)


def test_missing_files_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="is not a file"):
        dds.choose_profile({dds.CHOICE_ENV: str(tmp_path / "nope.xml")})
    with pytest.raises(ValueError, match="FASTRTPS_DEFAULT_PROFILES_FILE"):
        dds.choose_profile({dds.FASTDDS_ENV: str(tmp_path / "nope.xml")})


@pytest.mark.parametrize("path", [dds.LOCALHOST_PROFILE, dds.NETWORK_PROFILE])
def test_profiles_switch_shared_memory_off(path):
    root = ET.parse(path).getroot()
    part = root.find("p:participant", NS)
    assert part.get("is_default_profile") == "true"
    rtps = part.find("p:rtps", NS)
    assert rtps.findtext("p:useBuiltinTransports", namespaces=NS) == "false"
    used = [t.text for t in rtps.findall("p:userTransports/p:transport_id", NS)]
    kinds = {d.findtext("p:transport_id", namespaces=NS): d.findtext("p:type", namespaces=NS)
             for d in root.findall("p:transport_descriptors/p:transport_descriptor", NS)}
    assert used and all(kinds[u] == "UDPv4" for u in used)


def test_localhost_profile_stays_on_the_loopback():
    root = ET.parse(dds.LOCALHOST_PROFILE).getroot()
    white = [a.text for a in root.findall(".//p:transport_descriptor/p:interfaceWhiteList/p:address", NS)]
    assert white == ["127.0.0.1"]
    # the only unicast locator announced (rmw_fastrtps adds shared memory of its own under LOCALHOST; with no
    # shared-memory locator announced it carries nothing: tests/test_transport.py checks that on processes)
    locs = root.findall(".//p:rtps/p:defaultUnicastLocatorList/p:locator", NS)
    assert [(loc[0].tag.split("}")[1], loc[0].findtext("p:address", namespaces=NS)) for loc in locs] == \
        [("udpv4", "127.0.0.1")]
