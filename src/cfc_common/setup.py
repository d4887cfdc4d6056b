from setuptools import find_packages, setup

package_name = 'cfc_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'PyYAML'],
    zip_safe=True,
    maintainer='cfc developers',
    maintainer_email='dev@cfc.invalid',
    description=('What every cfc node shares: node main, parameter declaration, QoS, conversions, '
                 'topic names, message builders, lockstep acknowledgement.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
