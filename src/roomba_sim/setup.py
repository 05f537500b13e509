from glob import glob

from setuptools import find_packages, setup

package_name = 'roomba_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'roomba_sim': ['maps/*.txt']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='LfO toolkit maintainers',
    maintainer_email='lfo@example.org',
    description=('Grid-world Roomba simulator: 40x60 maps, percepts and the six strategies of '
                 'Tirnauca et al. 2016, with sim and strategy nodes.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim = roomba_sim.entry:sim',
            'strategy = roomba_sim.entry:strategy',
        ],
    },
)
