from glob import glob

from setuptools import find_packages, setup

package_name = 'sbj_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.json')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SBJ maintainers',
    maintainer_email='maintainers@sbj-robot.org',
    description='Parameter files, launch files and the demo orchestration of the SBJ.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'demo = sbj_bringup.demo:main',
            'foxglove_bridge = sbj_bringup.foxglove_bridge:main',
        ],
    },
)
