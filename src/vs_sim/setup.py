from setuptools import find_packages, setup

package_name = 'vs_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    package_data={package_name: ['*.yaml']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='VS Workbench Maintainers',
    maintainer_email='maintainers@vs-workbench.dev',
    description='Simulated camera and scene nodes publishing feature points and the simulation clock.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={'console_scripts': [
        'camera_node = vs_sim.camera_node:main',
        'sim_node = vs_sim.sim_node:main',
    ]},
)
