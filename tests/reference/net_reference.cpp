// Trainable-parameter counts of the paper's CNN family, counted by libtorch's C++ frontend
// (torch::nn modules), written here from the paper's description independently of
// crates/net/src/model.rs: six blocks of a 3x3 convolution without bias, batch
// normalisation, 2x2 max pooling and ReLU (the residual variant adds a projection skip: a
// 1x1 convolution without bias and batch normalisation), then one dense layer, or two with
// a hidden layer of 256 between. The Euler head has 6 outputs, the 6D head 9.
//
// Build and run (scripts/net-reference does both) to refresh parameter_counts.json, which
// the net crate's tests compare with the tch model.
#include <torch/torch.h>

#include <cstdio>
#include <vector>

struct Block : torch::nn::Module {
    torch::nn::Conv2d conv{nullptr}, skip{nullptr};
    torch::nn::BatchNorm2d bn{nullptr}, skip_bn{nullptr};
    Block(int64_t cin, int64_t cout, bool residual) {
        conv = register_module("conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(cin, cout, 3).padding(1).bias(false)));
        bn = register_module("bn", torch::nn::BatchNorm2d(cout));
        if (residual) {
            skip = register_module("skip", torch::nn::Conv2d(torch::nn::Conv2dOptions(cin, cout, 1).bias(false)));
            skip_bn = register_module("skip_bn", torch::nn::BatchNorm2d(cout));
        }
    }
    torch::Tensor forward(torch::Tensor x) {
        auto y = bn->forward(conv->forward(x));
        if (skip) y = y + skip_bn->forward(skip->forward(x));
        return torch::relu(torch::max_pool2d(y, 2));
    }
};

struct Net : torch::nn::Module {
    std::vector<std::shared_ptr<Block>> blocks;
    torch::nn::Sequential dense;
    Net(int64_t w, int64_t h, int64_t channels, bool residual, int dense_layers, int64_t outputs) {
        const int64_t widths[6] = {16, 32, 48, 64, 96, 128};
        int64_t cin = channels;
        for (int i = 0; i < 6; ++i) {
            blocks.push_back(register_module("block" + std::to_string(i), std::make_shared<Block>(cin, widths[i], residual)));
            cin = widths[i];
        }
        int64_t flat = cin * (w >> 6) * (h >> 6);
        if (dense_layers == 2) {
            dense = torch::nn::Sequential(torch::nn::Linear(flat, 256), torch::nn::ReLU(), torch::nn::Linear(256, outputs));
        } else {
            dense = torch::nn::Sequential(torch::nn::Linear(flat, outputs));
        }
        register_module("dense", dense);
    }
    torch::Tensor forward(torch::Tensor x) {
        for (auto& b : blocks) x = b->forward(x);
        return dense->forward(torch::flatten(x, 1));
    }
};

int main() {
    struct Config { const char* block; int dense; const char* head; int64_t w, h, c; };
    const Config configs[] = {
        {"simple", 1, "euler", 128, 128, 3},
        {"residual", 2, "sixd", 128, 128, 3},
        {"simple", 2, "euler", 96, 96, 1},
        {"residual", 1, "sixd", 256, 192, 3},
    };
    std::printf("{\n \"torch\": \"%s\",\n \"networks\": [\n", TORCH_VERSION);
    for (size_t k = 0; k < sizeof(configs) / sizeof(configs[0]); ++k) {
        const Config& c = configs[k];
        const int64_t outputs = std::string(c.head) == "euler" ? 6 : 9;
        Net net(c.w, c.h, c.c, std::string(c.block) == "residual", c.dense, outputs);
        auto out = net.forward(torch::zeros({2, c.c, c.h, c.w}));
        TORCH_CHECK(out.size(0) == 2 && out.size(1) == outputs);
        int64_t n = 0;
        for (const auto& p : net.parameters()) if (p.requires_grad()) n += p.numel();
        std::printf("  {\"block\": \"%s\", \"dense_layers\": %d, \"head\": \"%s\", \"width\": %ld, \"height\": %ld, "
                    "\"channels\": %ld, \"parameters\": %ld}%s\n",
                    c.block, c.dense, c.head, (long)c.w, (long)c.h, (long)c.c, (long)n, k + 1 < 4 ? "," : "");
    }
    std::printf(" ]\n}\n");
}
