from setuptools import setup

package_name = "fivebar_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    package_data={package_name: ["config/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (f"share/{package_name}/config", ["fivebar_sim/config/dextar_nominal.yaml"]),
    ],
    install_requires=["setuptools"],
    # colcon test runs pytest on test/ for packages whose test extras name it
    extras_require={"test": ["pytest"]},
    zip_safe=False,
    description="Five-bar plant: kinematics, closed-chain dynamics (Pinocchio), sensors, plant node",
    license="Apache-2.0",
    entry_points={"console_scripts": ["plant = fivebar_sim.plant_node:main"]},
)
