"""Dataset access (filled in by the io layer)."""


class Dataset:  # placeholder replaced in the io commit
    pass


def open_dataset(path):
    raise NotImplementedError
