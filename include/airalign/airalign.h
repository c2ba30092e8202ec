// airalign's public C++ API (docs/architecture.md §4). Link airalign::airalign (libtorch) for everything, or
// airalign::core (no libtorch) for the metric and the feature-store reader without the features.
#pragma once

#include "airalign/aligner.h"
#include "airalign/error.h"
#include "airalign/extract.h"
#include "airalign/feature_store.h"
#include "airalign/metric.h"
#include "airalign/predict.h"
#include "airalign/train.h"
#include "airalign/types.h"
#include "airalign/version.h"
