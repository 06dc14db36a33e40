"""The emulated drive's EDS (seat_canopen/eds/seat_drive.eds) is a CiA 306 file: canopen's own
parser reads it, the mandatory objects are there with their CiA 301 types, it is a CiA 402
drive with cyclic synchronous torque in 0x6502, and every default PDO mapping points at a
mappable object of the right size (no ROS, no process)."""
from __future__ import annotations

import configparser

import canopen
import pytest
from canopen.objectdictionary import ODArray, ODRecord, ODVariable
from canopen.objectdictionary import datatypes as dt

from seat_canopen.drive import EDS_PATH


@pytest.fixture(scope="module")
def od():
    return canopen.import_od(EDS_PATH, node_id=3)


@pytest.fixture(scope="module")
def ini():
    cp = configparser.ConfigParser(strict=True)     # CiA 306 is an INI file: no duplicates
    cp.optionxform = str
    cp.read(EDS_PATH, encoding="ascii")
    return cp


def test_canopen_parses_it_and_the_mandatory_objects_are_listed(od, ini):
    listed = {int(ini["MandatoryObjects"][str(i)], 0)
              for i in range(1, int(ini["MandatoryObjects"]["SupportedObjects"]) + 1)}
    assert listed == {0x1000, 0x1001, 0x1018}
    for index in listed:
        assert index in od, f"0x{index:04X} listed as mandatory but not parsed"
    assert ini["FileInfo"]["EDSVersion"] == "4.0"


def test_mandatory_objects_have_their_cia301_types(od):
    dev = od[0x1000]
    assert isinstance(dev, ODVariable) and dev.data_type == dt.UNSIGNED32
    assert dev.access_type == "ro"
    assert dev.default & 0xFFFF == 402, "device type: the CiA 402 profile"
    err = od[0x1001]
    assert isinstance(err, ODVariable) and err.data_type == dt.UNSIGNED8
    ident = od[0x1018]
    assert isinstance(ident, ODRecord)
    for sub in (1, 2, 3, 4):
        assert ident[sub].data_type == dt.UNSIGNED32
    assert ident[1].default != 0, "vendor id"


def test_identity_matches_the_device_info(od, ini):
    info = ini["DeviceInfo"]
    assert od[0x1018][1].default == int(info["VendorNumber"], 0)
    assert od[0x1018][2].default == int(info["ProductNumber"], 0)
    assert od[0x1018][3].default == int(info["RevisionNumber"], 0)


def test_cyclic_synchronous_torque_and_the_cst_objects(od):
    modes = od[0x6502]
    assert modes.data_type == dt.UNSIGNED32
    assert modes.default & (1 << 9), "0x6502 bit 9: cyclic synchronous torque"
    assert od[0x6060].data_type == dt.INTEGER8 and od[0x6061].data_type == dt.INTEGER8
    for index, kind in ((0x6040, dt.UNSIGNED16), (0x6041, dt.UNSIGNED16),
                        (0x6071, dt.INTEGER16), (0x6077, dt.INTEGER16),
                        (0x6064, dt.INTEGER32), (0x606C, dt.INTEGER32),
                        (0x6072, dt.UNSIGNED16), (0x6076, dt.UNSIGNED32),
                        (0x6007, dt.INTEGER16)):
        assert od[index].data_type == kind, f"0x{index:04X}"
    assert od[0x6040].pdo_mappable and od[0x6071].pdo_mappable
    assert od[0x6041].pdo_mappable and od[0x6077].pdo_mappable
    assert od[0x6076].default > 0


def test_heartbeat_objects(od):
    assert isinstance(od[0x1016], (ODArray, ODRecord))
    assert od[0x1016][1].data_type == dt.UNSIGNED32
    assert od[0x1017].data_type == dt.UNSIGNED16


def test_pdo_counts_match_the_device_info(od, ini):
    info = ini["DeviceInfo"]
    rx = [i for i in od.keys() if 0x1400 <= i < 0x1600]
    tx = [i for i in od.keys() if 0x1800 <= i < 0x1A00]
    assert len(rx) == int(info["NrOfRXPDO"])
    assert len(tx) == int(info["NrOfTXPDO"])
    for comm in rx + tx:
        assert comm + 0x200 in od, f"PDO 0x{comm:04X} has no mapping object"


@pytest.mark.parametrize("base", [0x1600, 0x1A00])
def test_default_pdo_mappings_name_mappable_objects_of_their_size(od, base):
    for index in (i for i in od.keys() if base <= i < base + 0x200):
        m = od[index]
        n = m[0].default
        assert n <= 8
        bits = 0
        for sub in range(1, n + 1):
            v = m[sub].default
            obj, osub, length = v >> 16, (v >> 8) & 0xFF, v & 0xFF
            assert obj in od, f"0x{index:04X}:{sub} maps absent 0x{obj:04X}"
            var = od[obj] if isinstance(od[obj], ODVariable) else od[obj][osub]
            assert var.pdo_mappable, f"0x{obj:04X}:{osub} is not PDO-mappable"
            assert var.STRUCT_TYPES[var.data_type].size * 8 == length, f"0x{obj:04X}"
            bits += length
        assert bits <= 64, f"0x{index:04X} maps {bits} bits"


def test_a_broken_eds_is_refused_by_the_same_parser(tmp_path):
    """The parser is strict enough for the checks above to mean something."""
    text = open(EDS_PATH, encoding="ascii").read()
    bad = tmp_path / "bad.eds"
    bad.write_text(text.replace("[1018sub1]", "[1018sub1]\n[1018sub1]", 1), encoding="ascii")
    with pytest.raises(Exception):
        canopen.import_od(str(bad))


def test_the_emulators_state_block_is_real64_one_object_per_tpdo(od):
    """The recorded states are the drive's own doubles (the re-simulation is exact)."""
    for sub in range(1, 9):
        assert od[0x2130][sub].data_type == dt.REAL64
    for n in range(4, 12):
        m = od[0x1A00 + n - 1]
        assert m[0].default == 1 and m[1].default == 0x21300040 | (n - 3) << 8
    cob = [od[0x1800 + i][1].default for i in range(11)]
    assert len(set(cob)) == 11, "every TPDO has its own COB-ID"
