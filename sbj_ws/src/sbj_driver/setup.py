from glob import glob

from setuptools import find_packages, setup

package_name = 'sbj_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/eds', glob('eds/*.eds')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SBJ maintainers',
    maintainer_email='maintainers@sbj-robot.org',
    description='Hardware driver of the SBJ over CANopen, with a drive emulator.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'driver_node = sbj_driver.driver_node:main',
        ],
    },
)
