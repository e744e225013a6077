"""Reading an agent's logs into the curves that studies compare at equal episode counts."""
from gyre_trainer.experiments.results import learning_curves
from gyre_trainer.jsonl import write_records


def test_learning_curves_key_both_metrics_by_training_episodes(tmp_path):
    write_records(tmp_path / 'evals.jsonl', [{'train_episodes': 2, 'success_rate': 0.25},
                                             {'train_episodes': 4, 'success_rate': 0.5}])
    write_records(tmp_path / 'metrics.jsonl', [{'episode': e, 'success_ma200': e / 10}
                                               for e in range(3)])
    with open(tmp_path / 'metrics.jsonl', 'a') as f:
        f.write('{"episode": 3, "succ')  # a run still writing: its torn last line is not read
    val, ma = learning_curves(tmp_path)
    assert val == {2: 0.25, 4: 0.5}
    assert ma == {1: 0.0, 2: 0.1, 3: 0.2}  # episode 0 is the first: one episode trained
