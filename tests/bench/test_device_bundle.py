"""The device bundle's dm_control trimming: domain imports guarded, pins read from constraints."""
import importlib.util
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("device_bundle", ROOT / "bench" / "device_bundle.py")
device_bundle = importlib.util.module_from_spec(spec)
spec.loader.exec_module(device_bundle)


def test_domain_imports_are_guarded(tmp_path):
    init = tmp_path / "__init__.py"
    init.write_text("import inspect\nfrom dm_control.suite import walker\n"
                    "from dm_control.suite import quadruped\nfrom dm_control.rl import control\n")
    device_bundle.guard_domain_imports(init)
    text = init.read_text()
    assert text.count("except ImportError") == 2
    assert "from dm_control.rl import control\n" in text  # only the domains
    compile(text, str(init), "exec")


def test_pins_come_from_constraints():
    pins = device_bundle.pins()
    assert pins["mujoco"] == "4.0.1" and pins["ruamel.yaml"] == "0.19.1"
    assert all(name.lower() in pins for name in device_bundle.PURE + device_bundle.BINARY)
