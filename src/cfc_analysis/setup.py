from setuptools import find_packages, setup

package_name = 'cfc_analysis'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'matplotlib', 'rosbags', 'PyYAML'],
    zip_safe=True,
    maintainer='cfc developers',
    maintainer_email='dev@cfc.invalid',
    description=('A recorded run read without ROS: metrics, settling, claims, figures and the '
                 'report.'),
    license='Apache-2.0',
)
