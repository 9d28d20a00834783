from setuptools import setup

package_name = "fivebar_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name, f"{package_name}.nodes", f"{package_name}.bag", f"{package_name}.view",
              f"{package_name}.study"],
    package_data={package_name: ["scenarios/*.yaml", "studies/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (f"share/{package_name}/launch", ["launch/cell.launch.py"]),
        (f"share/{package_name}/scenarios", ["fivebar_control/scenarios/paper.yaml"]),
    ],
    install_requires=["setuptools"],
    # colcon test runs pytest on test/ for packages whose test extras name it
    extras_require={"test": ["pytest"]},
    zip_safe=False,
    description="Trajectory, supervisor, CTC and virtual-constraint controllers, recorder, fivebar CLI",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "fivebar = fivebar_control.cli:main",
        "trajectory_generator = fivebar_control.nodes.trajectory_generator:main",
        "supervisor = fivebar_control.nodes.supervisor:main",
        "ctc_controller = fivebar_control.nodes.ctc_controller:main",
        "vc_controller = fivebar_control.nodes.vc_controller:main",
        "recorder = fivebar_control.nodes.recorder:main",
        "mechanism_publisher = fivebar_control.nodes.mechanism_publisher:main",
        "state_estimator = fivebar_control.nodes.state_estimator:main",
    ]},
)
