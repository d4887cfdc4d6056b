from setuptools import find_packages, setup

package_name = 'cfc_sweep'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'matplotlib', 'PyYAML', 'distributed',
                      'optuna'],
    zip_safe=True,
    maintainer='cfc developers',
    maintainer_email='dev@cfc.invalid',
    description=('Sweeps and tuning of experiments: many runs on this machine or a Dask '
                 'distributed cluster (cfc-sweep, cfc-tune).'),
    license='Apache-2.0',
)
