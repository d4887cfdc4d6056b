from setuptools import find_packages, setup

package_name = 'cfc_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'mcap', 'PyYAML'],
    zip_safe=True,
    maintainer='cfc developers',
    maintainer_email='dev@cfc.invalid',
    description=('Bags without ROS: the rosbag2 layout, writer, reader, recovery and message '
                 'definitions.'),
    license='Apache-2.0',
)
