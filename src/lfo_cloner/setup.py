from glob import glob

from setuptools import find_packages, setup

package_name = 'lfo_cloner'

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
    description=('Behavioural cloning: PFA policy and DT, PNN, kNN, RProp-MLP, Naive Bayes '
                 'baselines, predictive accuracy, Monte Carlo distance, and the clone node.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'experiment = lfo_cloner.entry:experiment',
            'clone = lfo_cloner.entry:clone',
            'fit = lfo_cloner.entry:fit',
        ],
    },
)
