from setuptools import find_packages, setup

package_name = 'vs_report'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='VS Workbench Maintainers',
    maintainer_email='maintainers@vs-workbench.dev',
    description='The reproduction report: claims, tables and figures as a pure function of a sweep results directory.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={'console_scripts': []},
)
