"""Reading and writing WOMD files (no TensorFlow): ``Scenario`` TFRecords and ``tf.Example``.

    from mgtr_ref.io import read_scenarios, write_scenarios
    scenes = read_scenarios("training.tfrecord-00000-of-01000")

Every reader is streaming (``iter_scenarios`` holds one record at a time). Errors name the file,
the record index, its byte offset and, where it applies, the field.

Taught in notebook 01 (``notebooks/01_scenes.ipynb``).
"""
from mgtr_ref.io.tfrecord import RecordError, SkipReport, TFRecordWriter, iter_records
from mgtr_ref.io.womd import (iter_scenarios, read_scenario, read_scenarios, scenario_files,
                              scenario_ids, write_scenarios)
from mgtr_ref.io.womd_scenario import FieldError, decode_scenario, encode_scenario
from mgtr_ref.io.womd_tf_example import decode_tf_example

__all__ = ["RecordError", "SkipReport", "TFRecordWriter", "iter_records", "iter_scenarios",
           "read_scenario", "read_scenarios", "scenario_files", "scenario_ids",
           "write_scenarios", "FieldError", "decode_scenario", "encode_scenario",
           "decode_tf_example"]
