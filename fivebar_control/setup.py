from setuptools import setup

package_name = "fivebar_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    package_data={package_name: ["scenarios/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    description="Trajectory, supervisor, CTC and virtual-constraint controllers, recorder, fivebar CLI",
    license="Apache-2.0",
    entry_points={"console_scripts": ["fivebar = fivebar_control.cli:main"]},
)
