from setuptools import find_packages, setup

package_name = 'sbj_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SBJ maintainers',
    maintainer_email='maintainers@sbj-robot.org',
    description='Lookup tables, deviation detection and the juggling commander of the SBJ.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'deviation_node = sbj_planner.deviation_node:main',
            'table_server = sbj_planner.table_server:main',
            'commander_node = sbj_planner.commander_node:main',
            'build_tables = sbj_planner.build_tables:main',
            'plot_tables = sbj_planner.plot_tables:main',
        ],
    },
)
