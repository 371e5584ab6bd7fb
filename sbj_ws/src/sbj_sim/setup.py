from setuptools import find_packages, setup

package_name = 'sbj_sim'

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
    description='Simulator of the SBJ and the offline closed loop.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'ball_stability = sbj_sim.ball_stability:main',
            'monte_carlo = sbj_sim.monte_carlo:main',
            'sim_node = sbj_sim.sim_node:main',
            'simulate = sbj_sim.simulate:main',
            'swing_up_study = sbj_sim.swing_up_study:main',
        ],
    },
)
