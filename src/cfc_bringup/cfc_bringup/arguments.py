"""The command lines' parser: a usage error is one line and exit code 2. Free of ROS."""

import argparse


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser, but a usage error is one line (``prog: message``), exit 2."""

    def error(self, message):
        self.exit(2, f'{self.prog}: {message} (see --help)\n')
