"""Package discovery for setuptools; all metadata lives in ``pyproject.toml``.

Two source trees install under other names: ``cli/`` as ``wiggle_cli`` (no top-level
``cli`` module in site-packages) and ``profiles/`` as ``wiggle.profiles`` (the presets,
read with ``importlib.resources``; the repository keeps its one copy at the top level).
``pyproject.toml`` cannot rename a discovered tree, so the discovery is written here:
every package below ``wiggle/`` and ``cli/`` is found, none is listed by hand.
"""

from setuptools import Extension, find_namespace_packages, find_packages, setup

RENAMED = {"cli": "wiggle_cli", "profiles": "wiggle.profiles"}

packages = find_packages(include=["wiggle", "wiggle.*"])
package_dir = {"wiggle": "wiggle"}
for tree, name in RENAMED.items():
    # Namespace discovery: the preset folders hold data, not modules, and need no __init__.py.
    for sub in find_namespace_packages(where=tree, exclude=["*__pycache__*"]):
        packages.append(f"{name}.{sub}")
        package_dir[f"{name}.{sub}"] = f"{tree}/{sub.replace('.', '/')}"
    packages.append(name)
    package_dir[name] = tree

# The OpenHaptics servo callback in C (wiggle/devices/hd_servo.c). A plain shared library
# loaded with ctypes, built with the system compiler where there is one: optional, so an
# install without a compiler succeeds and wiggle uses its ctypes callback instead.
servo = Extension(
    "wiggle.devices._hd_servo",
    sources=["wiggle/devices/hd_servo.c"],
    extra_compile_args=["-O2", "-std=c11"],
    libraries=["m"],
    optional=True,
)

setup(
    ext_modules=[servo],
    packages=packages,
    package_dir=package_dir,
    package_data={
        "wiggle": ["py.typed"],
        # Every preset, reference set and example, whatever its suffix.
        **{name: ["*"] for name in packages if name.startswith("wiggle.profiles")},
    },
    exclude_package_data={"": ["*.pyc"]},
)
