"""Print the pip freeze of the running venv as a lock, minus distributions pip did not install.

The ROS wheels carry egg-info metadata of their inner Python packages (`action_msgs`, `rclpy`, ...);
pip freeze lists those too, but no index serves them, so `pip install -r` of such a lock fails.
"""
import importlib.metadata
import re
import subprocess
import sys

HEADER = '# pip freeze of .venv without wheel-embedded metadata (make lock); edit requirements.in instead.'


def installed_by_pip(name):
    try:
        installer = importlib.metadata.distribution(name).read_text('INSTALLER')
    except importlib.metadata.PackageNotFoundError:
        return False
    return (installer or '').strip() == 'pip'


def main():
    freeze = subprocess.run(
        [sys.executable, '-m', 'pip', 'freeze', '--all', '--exclude', 'pip', '--exclude-editable',
         '--disable-pip-version-check'], check=True, capture_output=True, text=True).stdout.splitlines()
    print(HEADER)
    for line in freeze:
        name = re.split(r'[=<>@ ]', line, maxsplit=1)[0]
        if installed_by_pip(name):
            print(line)


if __name__ == '__main__':
    main()
