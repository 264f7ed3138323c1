"""ament_python package gyro_allan (colcon build on a robot; pip install . elsewhere)."""

from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE = "gyro_allan"

# The Allan variance's record-length loops (gyro_allan/core/_kernels.c: why C, not numba).
# Reassociation lets the compiler keep the partial sums in vector lanes, as numba's fastmath
# did; nothing else of -ffast-math (inf, NaN and errno-free maths are not assumed).
KERNELS = Extension(
    f"{PACKAGE}.core._kernels", [f"{PACKAGE}/core/_kernels.c"],
    extra_compile_args=["-O3", "-fno-math-errno", "-fassociative-math", "-fno-signed-zeros",
                        "-fno-trapping-math", "-ffp-contract=fast"],
)

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "bench"]),
    ext_modules=[KERNELS],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        # launch_ros runs <prefix>/lib/gyro_allan/<executable>; a wheel (pip install .) ignores
        # setup.cfg's install_scripts, so the executables are also installed as data files
        (f"lib/{PACKAGE}", sorted(glob("libexec/*"))),
    ],
    python_requires=">=3.10",
    # matplotlib is a dependency, not an extra: the CLI writes allan.png by default
    install_requires=["numpy>=1.24", "scipy>=1.10", "pyserial>=3.5", "rosbags>=0.10", "PyYAML>=6",
                      "matplotlib>=3.6", "threadpoolctl>=3.1"],
    extras_require={"arma": ["statsmodels>=0.14"], "spidev": ["spidev>=3.5"],
                    "fleet": ["dask[distributed]>=2024.1"]},
    zip_safe=False,
    maintainer="gyro_allan developers",
    maintainer_email="gyro-allan@example.com",
    description="Allan-deviation noise identification (IEEE Std 952) for MEMS gyros, with ROS 2 nodes.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "gyro-allan = gyro_allan.cli:run",
            "crm100_driver = gyro_allan.nodes.crm100_driver:main",
            "crm100_emulator = gyro_allan.emulator:main",
            "imu_recorder = gyro_allan.nodes.recorder:main",
            "noise_analysis = gyro_allan.nodes.analysis:main",
            "crm100_demo = gyro_allan.graph:main",
        ],
    },
)
