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
            'experiment = lfo_recognizer.entry:experiment',
            'record = lfo_recognizer.entry:record',
            'train = lfo_recognizer.entry:train',
            'recognize = lfo_recognizer.entry:recognize',
            'plot = lfo_recognizer.entry:plot',
            'train_classifier = lfo_recognizer.entry:train_classifier',
        ],
    },
)
