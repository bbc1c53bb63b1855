import pytest

from host.config import (ConfigError, apply_overrides, available, load_preset, load_printer,
                         parse_region)


def test_shipped_printers_load():
    assert {"ultimaker2plus", "raise3d_n2", "generic_marlin"} <= set(available("printers"))
    um2 = load_printer("ultimaker2plus")
    assert um2.machine.filament_diameter == 2.85
    assert (um2.machine.bed_x, um2.machine.bed_y, um2.machine.max_z) == (223.0, 220.0, 205.0)
    assert um2.serial.baud == 250000 and um2.serial.firmware == "um2"
    assert um2.serial.command_buffer == 8
    n2 = load_printer("raise3d_n2")
    assert n2.machine.filament_diameter == 1.75 and n2.machine.bed_x == 305.0
    generic = load_printer("generic_marlin")
    assert generic.serial.baud == 115200 and generic.machine.max_z == 250.0


def test_default_preset_is_the_papers():
    s = load_preset()
    assert (s.delta, s.th_min, s.th_max, s.nozzle_diameter) == (0.045, 0.05, 0.2, 0.4)
    assert (s.infill_density, s.infill_angles, s.wall_thickness) == (0.10, (0.0, 90.0), 1.0)
    assert (s.hotend_temp, s.bed_temp, s.print_speed) == (200.0, 60.0, 60.0)
    assert s.cusp_range == (0.05, 0.2)


def test_unknown_key_in_profile_names_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    text = (load_printer.__globals__["CONFIG_DIR"] / "printers" / "generic_marlin.toml").read_text()
    bad.write_text(text.replace("bed_x = 220.0", "bed_x = 220.0\nbed_xx = 1.0"))
    with pytest.raises(ConfigError) as err:
        load_printer(bad)
    assert str(bad) in str(err.value) and "machine.bed_xx: unknown key" in str(err.value)


def test_a_profile_may_choose_the_flow_rule_and_only_a_known_one(tmp_path):
    text = (load_printer.__globals__["CONFIG_DIR"] / "printers" / "raise3d_n2.toml").read_text()
    assert load_printer("raise3d_n2").serial.flow is None  # the firmware's own rule
    assert load_printer("generic_marlin").serial.flow == "conservative"  # chosen, see its file
    chosen = tmp_path / "queue.toml"
    chosen.write_text(text.replace("[serial]", '[serial]\nflow = "queue"'))
    assert load_printer(chosen).serial.flow == "queue"
    bad = tmp_path / "fast.toml"
    bad.write_text(text.replace("[serial]", '[serial]\nflow = "fast"'))
    with pytest.raises(ConfigError, match="serial.flow"):
        load_printer(bad)


def test_unknown_printer_lists_known_ones():
    with pytest.raises(ConfigError, match="known: .*ultimaker2plus"):
        load_printer("prusa_mk9")


def test_overrides_parse_values_and_reject_typos():
    s = apply_overrides(load_preset(), ["infill_density=0.2", "infill_angles=[45, 135]"],
                        layer_height=0.1, axis=None)
    assert s.infill_density == 0.2 and s.infill_angles == (45.0, 135.0) and s.layer_height == 0.1
    with pytest.raises(ConfigError, match="infil_density: unknown key"):
        apply_overrides(load_preset(), ["infil_density=0.2"])
    with pytest.raises(ConfigError, match="th_min"):
        apply_overrides(load_preset(), ["th_min=0.5"])


def test_region_spec():
    r = parse_region("z=20:35,delta=0.02")
    assert (r.z_min, r.z_max, r.delta, r.max_cusp) == (20.0, 35.0, 0.02, None)
    with pytest.raises(ConfigError, match="needs z="):
        parse_region("delta=0.02")
    with pytest.raises(ConfigError, match="empty"):
        parse_region("z=5:1")
