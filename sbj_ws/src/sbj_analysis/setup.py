from setuptools import find_packages, setup

package_name = 'sbj_analysis'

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
    description='Offline analysis of SBJ recordings and system identification.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'analyze = sbj_analysis.analyze:main',
            'identify = sbj_analysis.identify:main',
        ],
    },
)
