from setuptools import setup

package_name = "fivebar_msgs_py"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name, f"{package_name}.dds"],
    package_data={f"{package_name}.dds": ["*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    # colcon test runs pytest on test/ for packages whose test extras name it
    extras_require={"test": ["pytest"]},
    zip_safe=False,  # dds/loopback.xml is read from its installed path
    description="Interface contract of the five-bar cell (topics, QoS, joint names, layouts, conversions)",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
