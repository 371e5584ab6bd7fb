from glob import glob

from setuptools import find_packages, setup

package_name = 'sbj_model'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SBJ maintainers',
    maintainer_email='maintainers@sbj-robot.org',
    description='The SBJ model: dynamics, juggling constraints, nominal optimal control.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plot_nominal = sbj_model.plot_nominal:main',
        ],
    },
)
