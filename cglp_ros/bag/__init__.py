# Copyright 2026 cglp developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Bag I/O and analysis (ROS-free): rosbag2 bags in mcap or sqlite3, read and written.

Layout, after rosbags' own:

==========================  ================================================
``errors``                  :class:`BagError` and its subclasses
``storage``                 the :class:`StorageReader` protocol, batches, reports
``storage_mcap``            fast mcap reader (record scan, vectorised index)
``storage_sqlite3``         fast sqlite3 reader (stdlib sqlite3)
``storage_rosbags``         the rosbags fallback (``engine='rosbags'``)
``msgtypes``                per-reader message definitions (rosbags typestores)
``sinks``                   field extraction (JointState via the wire codec)
``layout``                  a bag directory: metadata.yaml, storage files, numbering
``reader``                  :func:`open_bag`, :func:`read_signal`, :func:`read_bag`
``writer``                  :func:`write_signal_bag`, :class:`BagWriter` (chunk CRCs),
                            :class:`SplitBagWriter` (one bag, ``<name>_N`` files)
``reindex``                 :func:`reindex`: metadata.yaml from the files present
``analysis``                :func:`analyze_bag`, :class:`BagAnalysis` (``.plot()``)
``plot``                    error and spectrum plots
==========================  ================================================

The JointState layout itself lives in :mod:`cglp_ros.wire.codec`, shared with
the nodes and the recorder.
"""
from cglp_ros.bag.analysis import analyze_bag, BagAnalysis, format_analysis
from cglp_ros.bag.errors import (
                                 BagError,
                                 EmptyBagError,
                                 MissingTopicError,
                                 NotABagError,
                                 TruncatedBagError,
)
from cglp_ros.bag.plot import plot_analyses
from cglp_ros.bag.reader import BagContents, BagReader, open_bag, read_bag, read_signal, Signal
from cglp_ros.bag.reindex import reindex, ReindexResult
from cglp_ros.bag.sinks import FieldSink, RawSink
from cglp_ros.bag.storage import MessageBatch, PartReport, StorageReader
from cglp_ros.bag.writer import BagWriter, joint_state_cdr, SplitBagWriter, write_signal_bag

__all__ = ['BagAnalysis', 'analyze_bag', 'format_analysis', 'plot_analyses',
           'BagError', 'EmptyBagError', 'MissingTopicError', 'NotABagError', 'TruncatedBagError',
           'BagContents', 'BagReader', 'Signal', 'open_bag', 'read_bag', 'read_signal',
           'FieldSink', 'RawSink', 'MessageBatch', 'PartReport', 'StorageReader',
           'BagWriter', 'SplitBagWriter', 'joint_state_cdr', 'write_signal_bag',
           'reindex', 'ReindexResult']
