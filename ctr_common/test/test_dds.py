"""ctr_common.dds: which Fast DDS profile a process gets, and what the profile files say."""
import xml.etree.ElementTree as ET

import pytest

from ctr_common import dds

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_localhost_gets_the_loopback_udp_profile():
    for env in ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "localhost"},
                {"ROS_LOCALHOST_ONLY": "1"}):
        assert dds.choose_profile(env, ipv6=True)[0] == dds.LOCALHOST_PROFILE, env
        assert dds.choose_profile(env, ipv6=False)[0] == dds.LOCALHOST4_PROFILE, env


def test_ipv6_loopback_probe_agrees_with_a_socket():
    import socket
    try:
        socket.socket(socket.AF_INET6, socket.SOCK_DGRAM).bind(("::1", 0))
        expected = True
    except OSError:
        expected = False
    assert dds.ipv6_loopback_works() is expected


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
    assert env[dds.FASTDDS_ENV] in (str(dds.LOCALHOST_PROFILE), str(dds.LOCALHOST4_PROFILE))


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


@pytest.mark.parametrize("path", [dds.LOCALHOST_PROFILE, dds.LOCALHOST4_PROFILE, dds.NETWORK_PROFILE])
def test_profiles_switch_shared_memory_off(path):
    root = ET.parse(path).getroot()
    part = root.find("p:participant", NS)
    assert part.get("is_default_profile") == "true"
    rtps = part.find("p:rtps", NS)
    assert rtps.findtext("p:useBuiltinTransports", namespaces=NS) == "false"
    used = [t.text for t in rtps.findall("p:userTransports/p:transport_id", NS)]
    kinds = {d.findtext("p:transport_id", namespaces=NS): d.findtext("p:type", namespaces=NS)
             for d in root.findall("p:transport_descriptors/p:transport_descriptor", NS)}
    assert used and all(kinds[u] in ("UDPv4", "UDPv6") for u in used)


def _unicast(root, path=".//p:rtps/p:defaultUnicastLocatorList/p:locator"):
    return [(loc[0].tag.split("}")[1], loc[0].findtext("p:address", namespaces=NS)) for loc in root.findall(path, NS)]


@pytest.mark.parametrize("path, kind, address", [(dds.LOCALHOST_PROFILE, "udpv6", "::1"),
                                                 (dds.LOCALHOST4_PROFILE, "udpv4", "127.0.0.1")])
def test_localhost_profiles_stay_on_the_loopback(path, kind, address):
    root = ET.parse(path).getroot()
    white = [a.text for a in root.findall(".//p:transport_descriptor/p:interfaceWhiteList/p:address", NS)]
    assert white == [address]
    # the only unicast data locator announced (rmw_fastrtps adds shared memory of its own under LOCALHOST; with no
    # shared-memory locator announced it carries nothing: tests/test_transport.py checks that on processes)
    assert _unicast(root) == [(kind, address)]
    # a reader that listens elsewhere (/joy, for drivers without the profile) listens on the loopback too
    for reader in root.findall("p:data_reader", NS):
        assert _unicast(reader, "p:unicastLocatorList/p:locator") == [("udpv4", "127.0.0.1")], \
            reader.get("profile_name")


@pytest.mark.parametrize("path", [dds.LOCALHOST_PROFILE, dds.LOCALHOST4_PROFILE])
def test_the_busy_writers_skip_positive_acks(path):
    root = ET.parse(path).getroot()
    names = {w.get("profile_name") for w in root.findall("p:data_writer", NS)
             if w.findtext("p:qos/p:disablePositiveAcks/p:enabled", namespaces=NS) == "true"}
    assert {"/servo_jv", "/measured_js", "/controller/state", "/sim/ground_truth"} <= names
    assert "/estop" not in names  # latched: its last sample must stay until every reader has it
