from elbow_common.testing import isolate_dds

isolate_dds()  # test_training starts fk_node (a DDS participant) with a trained model
