"""The shipped Fast DDS profile: found, well-formed, discovery timing only, applied unless the user has one."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from mwmr_control.share import dds_profile_env, dds_profile_path
from mwmr_sim.tools.processes import private_ros_env

NS = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_profile_changes_only_the_initial_announcements():
    path = dds_profile_path()
    assert path is not None and path.name == "fastdds_discovery.xml"
    root = ET.parse(path).getroot()
    participant = root.find("dds:profiles/dds:participant", NS)
    assert participant.get("is_default_profile") == "true"
    announcements = participant.find("dds:rtps/dds:builtin/dds:discovery_config/dds:initialAnnouncements", NS)
    assert int(announcements.find("dds:count", NS).text) * 0.1 >= 1.0  # at least a second of announcements
    # No transports, QoS or peers: the localhost-only range stays rmw_fastrtps's.
    assert root.find("dds:profiles/dds:transport_descriptors", NS) is None
    assert participant.find("dds:rtps/dds:userTransports", NS) is None
    assert participant.find("dds:rtps/dds:builtin/dds:initialPeersList", NS) is None


def test_private_env_sets_the_profile_and_keeps_a_users_own(monkeypatch):
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    monkeypatch.delenv("FASTDDS_DEFAULT_PROFILES_FILE", raising=False)
    env = private_ros_env(123)
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds_profile_path())
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env["ROS_DOMAIN_ID"] == "123"
    mine = {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my_profile.xml"}
    assert dds_profile_env(mine)["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/etc/my_profile.xml"
