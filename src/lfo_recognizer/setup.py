from glob import glob

from setuptools import find_packages, setup

package_name = 'lfo_recognizer'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='LfO toolkit maintainers',
    maintainer_email='lfo@example.org',
    description=('Learning robot behaviour from observation: traces, PFAs (memory models 1-3), '
                 'behaviour recognition, MCAP recording and offline training.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'experiment = lfo_recognizer.experiment:entry_point',
            'record = lfo_recognizer.record_node:main',
            'train = lfo_recognizer.train:entry_point',
            'recognize = lfo_recognizer.recognize_node:main',
            'plot = lfo_recognizer.plot:entry_point',
        ],
    },
)
