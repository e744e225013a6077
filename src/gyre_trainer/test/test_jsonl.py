"""The one reader of JSON-lines logs: complete records while a writer appends."""
import pytest

from gyre_trainer.jsonl import read_records, write_records


def test_a_torn_last_line_is_left_out_and_corruption_is_named(tmp_path):
    path = tmp_path / 'm.jsonl'
    assert read_records(path) == []
    write_records(path, [{'episode': 0}, {'episode': 1}])
    assert [r['episode'] for r in read_records(path)] == [0, 1]
    with open(path, 'a') as f:
        f.write('{"episode": 2, "ret')  # a writer mid-line
    assert [r['episode'] for r in read_records(path)] == [0, 1]
    path.write_text('{"episode": 0}\n{"epis\n{"episode": 2}\n')
    with pytest.raises(ValueError, match=r'm.jsonl:2: not a JSON line'):
        read_records(path)
    path.write_text('[1, 2]\n')
    with pytest.raises(ValueError, match='not an object'):
        read_records(path)
