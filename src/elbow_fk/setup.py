from glob import glob

from setuptools import find_packages, setup

package_name = 'elbow_fk'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*.yaml', 'models/*.onnx', 'models/*.json']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('elbow_fk/data/*.yaml')),
        ('share/' + package_name + '/models', glob('elbow_fk/models/*.onnx') + glob('elbow_fk/models/*.json')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='elbow maintainers',
    maintainer_email='elbow@example.com',
    description='Kinematics, neural forward kinematics (ONNX, onnxruntime) and fk_node for the elbow prosthesis.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fk_node = elbow_fk.fk_node:main',
        ],
    },
)
