"""ament_python package definition for swg_actuator."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'swg_actuator'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/urdf', glob('urdf/*.xacro') + glob('urdf/*.urdf')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='swg_actuator maintainers',
    maintainer_email='maintainers@swg-actuator.dev',
    description='Strain-wave gear actuator simulation in a ROS 2 servo loop.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sim_node = swg_actuator.nodes.sim_node:main',
            'controller_node = swg_actuator.nodes.controller_node:main',
            'setpoint_node = swg_actuator.nodes.setpoint_node:main',
            'analyzer_node = swg_actuator.nodes.analyzer_node:main',
            'analyze_bag = swg_actuator.cli.analyze_bag:main',
            'sweep = swg_actuator.cli.sweep:main',
            'demo = swg_actuator.cli.demo:main',
        ],
    },
)
